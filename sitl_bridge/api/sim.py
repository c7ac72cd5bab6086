"""A simulated vehicle for scripts and notebooks: ``sitl-bridge sim`` in a subprocess.

>>> import sitl_bridge
>>> sitl_bridge.SimVehicle(flavor="px4").url      # not started yet: no port
Traceback (most recent call last):
...
sitl_bridge.errors.InputError: SimVehicle: not started (use it in a with block, or start())
"""

from __future__ import annotations

import subprocess
import tempfile
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType

from .. import procs
from ..errors import InputError, LinkError

__all__ = ["SimVehicle"]

#: How long the subprocess may take to import and bind its port on a busy machine, s.
READY_TIMEOUT_S = 60.0
#: How long it may take to stop after SIGTERM before it is killed, s.
STOP_TIMEOUT_S = 10.0


class SimVehicle:
    """Our simulated MAVLink quadrotor (``sitl-bridge sim``) running in a subprocess.

    A context manager: ``with SimVehicle() as v:`` starts it on a free loopback UDP port and
    waits until it listens; leaving the block stops it (SIGTERM, then SIGKILL) whatever
    happened. Connect to ``v.url``.

    Parameters
    ----------
    flavor : {"px4", "ardupilot"}
        Which stack's parameter names and encoding it speaks.
    lockstep : bool
        Advance one control period per received setpoint (deterministic, as fast as the
        CPU allows) instead of real time.
    strict_params : bool
        Refuse PARAM_SET values outside the documented ranges (and NaN/inf), where the real
        stacks accept them.
    params : mapping of str to float, optional
        Start with these parameter values (``--param NAME=VALUE``).
    seed : int
        Seed of the sensor noise.
    noise : bool
        Sensor noise on (the default) or off.
    physics_hz : int
        Physics rate, Hz (50-20000).
    airframe : str or pathlib.Path, optional
        Airframe TOML (default: Table I of the paper).
    signing_key : str or pathlib.Path, optional
        A key file: accept only frames signed with it.
    extra_args : sequence of str
        More ``sitl-bridge sim`` options.
    ready_timeout_s : float
        How long to wait for it to listen, s.
    """

    def __init__(self, *, flavor: str = "px4", lockstep: bool = False,
                 strict_params: bool = False, params: Mapping[str, float] | None = None,
                 seed: int = 0, noise: bool = True, physics_hz: int = 1000,
                 airframe: str | Path | None = None, signing_key: str | Path | None = None,
                 extra_args: tuple[str, ...] = (),
                 ready_timeout_s: float = READY_TIMEOUT_S) -> None:
        args = ["--flavor", flavor, "--seed", str(seed), "--physics-hz", str(physics_hz),
                "--noise", "default" if noise else "none"]
        if lockstep:
            args.append("--lockstep")
        if strict_params:
            args.append("--strict-params")
        for name, value in (params or {}).items():
            args += ["--param", f"{name}={value!r}"]
        if airframe is not None:
            args += ["--airframe", str(airframe)]
        if signing_key is not None:
            args += ["--signing-key", str(signing_key)]
        self.args = [*args, *extra_args]
        self.flavor = flavor
        self.ready_timeout_s = ready_timeout_s
        self._proc: subprocess.Popen[bytes] | None = None
        self._dir: tempfile.TemporaryDirectory[str] | None = None
        self._port: int | None = None
        #: what the process printed, set once it stopped
        self.stdout = ""
        self.stderr = ""
        self.returncode: int | None = None

    @property
    def port(self) -> int:
        """The UDP port it listens on (127.0.0.1)."""
        if self._port is None:
            raise InputError("SimVehicle: not started (use it in a with block, or start())")
        return self._port

    @property
    def url(self) -> str:
        """The connection string to reach it: ``udpout:127.0.0.1:PORT``."""
        return f"udpout:127.0.0.1:{self.port}"

    def start(self) -> SimVehicle:
        """Start the process and wait until it listens.

        Returns
        -------
        SimVehicle
            ``self``.

        Raises
        ------
        LinkError
            It exited first (its one-line error is in the message) or did not listen within
            ``ready_timeout_s``.
        """
        if self._proc is not None:
            return self
        self._dir = tempfile.TemporaryDirectory(prefix="mavquad-sim-")
        d = Path(self._dir.name)
        port_file = d / "port"
        cmd = procs.sim_command(*self.args, port_file=port_file)
        with open(d / "stdout", "wb") as out, open(d / "stderr", "wb") as err:
            self._proc = procs.start(cmd, stdout=out, stderr=err, cwd=d,
                                     stdin=subprocess.DEVNULL)
        try:
            try:
                self._port = procs.wait_port_file(port_file, self._proc, self.ready_timeout_s)
            except procs.ChildFailed as exc:
                self.stop()
                if exc.returncode is None:
                    raise LinkError(f"SimVehicle: not listening after "
                                    f"{self.ready_timeout_s:g} s") from None
                last = (self.stderr.strip().splitlines() or ["(no output)"])[-1]
                raise LinkError(f"SimVehicle: sitl-bridge sim exited "
                                f"({self.returncode}): {last}") from None
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> str:
        """Stop the process (SIGTERM; SIGKILL if it takes longer than 10 s).

        Returns
        -------
        str
            Its summary line (what ``sitl-bridge sim`` prints when it ends).
        """
        proc, self._proc = self._proc, None
        if proc is not None:
            self.returncode = procs.stop(proc, STOP_TIMEOUT_S)
        if self._dir is not None:
            d = Path(self._dir.name)
            self.stdout = (d / "stdout").read_text(errors="replace")
            self.stderr = (d / "stderr").read_text(errors="replace")
            self._dir.cleanup()
            self._dir = None
        self._port = None
        return self.stdout.strip()

    def __enter__(self) -> SimVehicle:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def __repr__(self) -> str:
        state = f"port {self._port}" if self._port is not None else "stopped"
        return f"SimVehicle({self.flavor!r}, {state})"
