"""Finding the SITL binaries and running processes that are always stopped.

Every process is started in its own session (process group) with stdin from /dev/null and
its output to a file in its working directory, and registered with :mod:`sitl_bridge.procs`,
whose :func:`~sitl_bridge.procs.stop_all` (at exit and, by :func:`install_signal_handlers`, on
SIGINT/SIGTERM) ends the groups: SIGTERM, then SIGKILL after a grace period.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import FrameType

from .. import procs
from ..errors import SitlMissing, StackError
from ..procs import stop_all

__all__ = ["SitlMissing", "StackError", "sitl_dir", "StackProcess", "stop_all",
           "install_signal_handlers", "ENV_SITL_DIR"]

#: The setting naming the folder that holds ``px4/`` and ``ardupilot/``.
ENV_SITL_DIR = "MAVQUAD_SITL_DIR"
_REPO = Path(__file__).resolve().parents[2]
#: Seconds between SIGTERM and SIGKILL when stopping a process group.
GRACE_S = 3.0


def sitl_dir(path: str | os.PathLike[str] | None = None) -> Path:
    """The SITL folder: ``path``, else ``$MAVQUAD_SITL_DIR``, else ``<repo>/../shared/sitl``.

    Raises
    ------
    SitlMissing
        The folder does not exist.
    """
    chosen = path if path is not None else os.environ.get(ENV_SITL_DIR)
    where = Path(chosen) if chosen else (_REPO.parent / "shared" / "sitl")
    if not where.is_dir():
        how = ("--sitl" if path is not None else ENV_SITL_DIR if chosen
               else f"the default (set {ENV_SITL_DIR} or --sitl)")
        raise SitlMissing(f"no SITL folder at {where} ({how})")
    return where


class StackProcess:
    """One started process (its own process group), its cwd and its output file."""

    def __init__(self, name: str, argv: Sequence[str], cwd: Path,
                 env: Mapping[str, str] | None = None) -> None:
        self.name = name
        self.cwd = cwd
        self.log_path = cwd / f"{name}.out"
        self._log = self.log_path.open("wb")
        full_env = dict(os.environ)
        full_env.update(env or {})
        try:
            self.proc = procs.start(argv, group=True, on_stop=self._log.close, cwd=cwd,
                                    env=full_env, stdin=subprocess.DEVNULL, stdout=self._log,
                                    stderr=subprocess.STDOUT)
        except OSError as exc:
            self._log.close()
            raise StackError(f"{name}: cannot start {argv[0]}: {exc.strerror}") from None

    @property
    def pid(self) -> int:
        """The process id (also its process group id)."""
        return int(self.proc.pid)

    def alive(self) -> bool:
        """Whether it still runs."""
        return self.proc.poll() is None

    def output(self) -> str:
        """Everything it wrote so far."""
        return self.log_path.read_text(errors="replace")

    def wait_for_output(self, pattern: str, timeout_s: float,
                        stop: Callable[[], bool] | None = None) -> re.Match[str]:
        """Poll its output for ``pattern`` (a regex) until ``timeout_s``.

        Raises
        ------
        StackError
            It exited first, or the deadline passed (its last lines are quoted).
        """
        deadline = time.monotonic() + timeout_s
        rx = re.compile(pattern)
        while True:
            m = rx.search(self.output())
            if m:
                return m
            if not self.alive():
                raise StackError(f"{self.name} exited ({self.proc.returncode}) before "
                                 f"{pattern!r}: {self._tail()}")
            if time.monotonic() >= deadline:
                raise StackError(f"{self.name}: no {pattern!r} within {timeout_s:g} s: "
                                 f"{self._tail()}")
            if stop is not None and stop():
                raise KeyboardInterrupt
            time.sleep(0.1)

    def _tail(self) -> str:
        lines = [ln for ln in self.output().splitlines() if ln.strip()]
        return " | ".join(lines[-3:]) or "(no output)"

    def stop(self) -> int | None:
        """End the process group: SIGTERM, SIGKILL after :data:`GRACE_S`. Idempotent."""
        procs.stop(self.proc, GRACE_S)
        self._log.close()
        return self.proc.returncode


def install_signal_handlers(on_signal: Callable[[], None] | None = None) -> None:
    """SIGINT/SIGTERM stop every started process, then raise KeyboardInterrupt."""

    def handler(_signum: int, _frame: FrameType | None) -> None:
        if on_signal is not None:
            on_signal()
        stop_all()
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def temp_cwd(prefix: str) -> Path:
    """A fresh temporary working directory (the stacks write parameters and logs there)."""
    return Path(tempfile.mkdtemp(prefix=f"mavquad-{prefix}-"))
