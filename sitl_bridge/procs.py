"""The processes this one starts: where they run, the registry that stops them, the launcher
of our simulated vehicle, and the wait for the port a child binds.

* **Placement.** A lockstep vehicle and its streamer share one CPU (no cross-core wake-ups):
  :func:`lockstep_cpu` chooses it from their UDP port, :func:`pin` and :func:`place` apply
  ``--cpu``, :func:`away_from_us` moves a helper child (a recorder) off a pinned CPU.
* **The registry.** Every child registered here (:func:`start` does it) is stopped by
  :func:`stop_all` on Ctrl-C, SIGTERM or at exit: SIGTERM to all first, SIGKILL to what is
  left after the grace time. A child started in its own session (``group=True``: a real
  stack with its helpers) is signalled as a process group.
* **Our vehicle.** :func:`sim_command` is the ``sitl-bridge sim`` command line every caller
  uses (the API's :class:`~sitl_bridge.api.sim.SimVehicle`, cold and warm campaign flights,
  the demo); :func:`wait_port_file` waits for the port it writes with ``--port-file``.

Layer 0: imports nothing of the bridge but its errors.
"""

from __future__ import annotations

import atexit
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .errors import ChildFailed, LinkError

__all__ = ["CPU_ANY", "pin", "lockstep_cpu", "place", "away_from_us", "ChildFailed",
           "start", "register", "unregister", "stop", "stop_all", "stopping", "sim_command",
           "bridge_command", "wait_port_file", "wait_file_text", "tail"]

#: ``--cpu any``: leave placement to the scheduler.
CPU_ANY = -1


def pin(cpu: int | None) -> None:
    """Pin this process to one CPU (None: leave it where it is).

    Raises
    ------
    LinkError
        This process may not run on that CPU (``--cpu``: exit 4, as a link it cannot open).
    """
    if cpu is None:
        return
    try:
        os.sched_setaffinity(0, {cpu})
    except (OSError, ValueError) as exc:
        raise LinkError(f"--cpu {cpu}: cannot pin to that CPU ({exc})") from None


def lockstep_cpu(port: int) -> int | None:
    """The CPU a lockstep vehicle and its streamer both choose by default, from the UDP port
    they share: one of the CPUs this process may use, ``port`` modulo their number (two
    flights on two ports tend to use two cores). None on a single CPU."""
    try:
        allowed = sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return None
    return allowed[port % len(allowed)] if len(allowed) > 1 else None


def place(cpu: int | None, port: int | None) -> None:
    """``--cpu N`` pins to N, ``--cpu any`` (:data:`CPU_ANY`) does not pin, no ``--cpu``
    pins to :func:`lockstep_cpu` of ``port`` (None: no default placement)."""
    if cpu == CPU_ANY:
        return
    pin(cpu if cpu is not None else (None if port is None else lockstep_cpu(port)))


def away_from_us(pid: int) -> None:
    """If this process is pinned (``--cpu``), run process ``pid`` on the other CPUs."""
    try:
        mine = os.sched_getaffinity(0)
        others = set(range(os.cpu_count() or 1)) - mine
        if others:
            os.sched_setaffinity(pid, others)
    except (AttributeError, OSError):
        pass


# -- the registry -----------------------------------------------------------------------

#: child -> (signal its process group, called once it is stopped)
_LIVE: dict[subprocess.Popen[Any], tuple[bool, Callable[[], None] | None]] = {}
_LOCK = threading.Lock()
_STOPPING = threading.Event()
#: Seconds a child has between SIGTERM and SIGKILL.
GRACE_S = 5.0


def register(proc: subprocess.Popen[Any], *, group: bool = False,
             on_stop: Callable[[], None] | None = None) -> None:
    """Stop ``proc`` with the others in :func:`stop_all` (``group``: its process group)."""
    with _LOCK:
        _LIVE[proc] = (group, on_stop)


def unregister(proc: subprocess.Popen[Any]) -> None:
    """Forget ``proc`` (it was reaped by its owner)."""
    with _LOCK:
        _LIVE.pop(proc, None)


def stopping() -> bool:
    """Whether :func:`stop_all` ran with ``refuse_new`` (a campaign that is stopping)."""
    return _STOPPING.is_set()


def start(cmd: Sequence[str], *, group: bool = False,
          on_stop: Callable[[], None] | None = None, **popen: Any) -> subprocess.Popen[Any]:
    """``subprocess.Popen(cmd, **popen)``, registered (``group``: in a session of its own).

    Raises
    ------
    ChildFailed
        :func:`stop_all` refuses new children (the campaign is stopping).
    OSError
        The program could not be started.
    """
    if _STOPPING.is_set():
        raise ChildFailed("stopping: no new process is started", None)
    proc: subprocess.Popen[Any] = subprocess.Popen(list(cmd), start_new_session=group,
                                                   **popen)
    register(proc, group=group, on_stop=on_stop)
    return proc


def _signal(proc: subprocess.Popen[Any], group: bool, sig: int) -> None:
    try:
        if group:
            os.killpg(proc.pid, sig)
        elif proc.poll() is None:
            proc.send_signal(sig)
    except (ProcessLookupError, PermissionError):
        pass


def stop(proc: subprocess.Popen[Any] | None, grace_s: float = GRACE_S) -> int | None:
    """Stop one child: SIGTERM, SIGKILL after ``grace_s``; unregister it. Idempotent.

    A group child's group is signalled even when its leader has gone (its helpers may not
    have). Returns its exit status.
    """
    if proc is None:
        return None
    with _LOCK:
        group, on_stop = _LIVE.get(proc, (False, None))
    if proc.poll() is None:
        _signal(proc, group, signal.SIGTERM)
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            _signal(proc, group, signal.SIGKILL)
            proc.wait()
    elif group:
        _signal(proc, group, signal.SIGKILL)
    unregister(proc)
    if on_stop is not None:
        on_stop()
    return proc.returncode


def stop_all(*, refuse_new: bool = False, grace_s: float = GRACE_S) -> int:
    """Stop every registered child, newest first: SIGTERM to all, then SIGKILL to those
    still running after ``grace_s``. ``refuse_new``: :func:`start` refuses from now on
    (a campaign stopping on Ctrl-C). Returns how many ended with a non-zero status."""
    if refuse_new:
        _STOPPING.set()
    with _LOCK:
        procs = list(reversed(_LIVE.items()))
    for proc, (group, _cb) in procs:
        if proc.poll() is None:
            _signal(proc, group, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for proc, _how in procs:
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    failed = 0
    for proc, _how in procs:
        stop(proc, grace_s=grace_s)
        failed += proc.returncode not in (0, None)
    return failed


atexit.register(stop_all)


# -- our vehicle and its port -----------------------------------------------------------

def bridge_command(*args: str) -> list[str]:
    """``sitl-bridge ARGS`` as this interpreter runs it (``python -m sitl_bridge.cli``)."""
    return [sys.executable, "-m", "sitl_bridge.cli", *args]


def sim_command(*args: str, listen: str = "udpin:127.0.0.1:0",
                port_file: str | Path | None = None) -> list[str]:
    """The ``sitl-bridge sim`` command line: listening on ``listen`` (default: a free
    loopback port), writing the port it bound to ``port_file``, then ``args``."""
    pf = ["--port-file", str(port_file)] if port_file is not None else []
    return bridge_command("sim", "--listen", listen, *pf, *args)


def tail(path: Path, n: int = 3) -> str:
    """The last ``n`` non-blank lines of a child's output file, joined by `` | ``."""
    try:
        lines = [s for s in path.read_text(errors="replace").splitlines() if s.strip()]
    except OSError:
        return ""
    return " | ".join(lines[-n:])


def wait_port_file(path: Path, proc: subprocess.Popen[Any], timeout_s: float, *,
                   output: Path | Callable[[], str] | None = None,
                   stop_waiting: Callable[[], bool] | None = None) -> int:
    """The port a child wrote to ``path`` (``--port-file``), once it has
    (:func:`wait_file_text` with the text read as a port number)."""
    return int(wait_file_text(path, proc, timeout_s, output=output, stop_waiting=stop_waiting,
                              parse=int))


def wait_file_text(path: Path, proc: subprocess.Popen[Any], timeout_s: float, *,
                   output: Path | Callable[[], str] | None = None,
                   stop_waiting: Callable[[], bool] | None = None,
                   parse: Callable[[str], Any] = str) -> Any:
    """What a child wrote to ``path`` (a port, a device), parsed, once it has.

    Parameters
    ----------
    path : Path
        The file (written whole, so a partial read cannot happen; it is read again until it
        parses).
    proc : subprocess.Popen
        The child; its end before the file appears fails the wait at once.
    timeout_s : float
        How long to wait, s.
    output : Path or callable, optional
        Where its output is (a file, or a function giving the text), quoted on failure.
    stop_waiting : callable, optional
        Polled; True gives up with KeyboardInterrupt (Ctrl-C elsewhere).

    Raises
    ------
    ChildFailed
        It exited first (its last output lines are quoted), or ``timeout_s`` passed.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            text = path.read_text().strip()
            if text:
                return parse(text)
        except (OSError, ValueError):
            pass
        if proc.poll() is not None:
            said = (output() if callable(output) else tail(output)) if output else ""
            last = " | ".join([s for s in said.splitlines() if s.strip()][-3:]) \
                if callable(output) else said
            raise ChildFailed(f"exit {proc.returncode} before binding: {last or '(no output)'}",
                              proc.returncode)
        if time.monotonic() > deadline:
            raise ChildFailed(f"no port after {timeout_s:g} s", None)
        if stop_waiting is not None and stop_waiting():
            raise KeyboardInterrupt
        time.sleep(0.01)
