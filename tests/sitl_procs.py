"""Helpers that start the real `sitl-bridge` processes on loopback for integration tests."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

#: How long a process may take to import and bind its port on a busy machine, s.
READY_TIMEOUT_S = 60.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def bridge(*args: str) -> list[str]:
    return [sys.executable, "-m", "sitl_bridge.cli", *args]


class Sim:
    """A running vehicle process; ``stdout``/``stderr``/``returncode`` are set once it ended."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.stdout = ""
        self.stderr = ""
        self.returncode: int | None = None


def wait_ready(proc: subprocess.Popen[str], port_file: Path, what: str,
               timeout_s: float = READY_TIMEOUT_S) -> None:
    """Wait until ``proc`` wrote its ``--port-file`` (it writes it once its port is bound);
    raise with its stderr if it exits first, or if the deadline passes."""
    deadline = time.monotonic() + timeout_s
    while not port_file.exists():
        if proc.poll() is not None:
            _out, err = proc.communicate()
            raise AssertionError(f"{what} exited early ({proc.returncode}): {err}")
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} did not bind its port within {timeout_s:g} s")
        time.sleep(0.01)


@contextlib.contextmanager
def _port_file() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="mavquad-port-") as d:
        yield Path(d) / "port"


@contextlib.contextmanager
def running_sim(port: int, *extra: str) -> Iterator[Sim]:
    """A vehicle process on udpin:127.0.0.1:PORT, yielded once its port is bound, stopped
    with SIGTERM at the end."""
    with _port_file() as pf:
        proc = subprocess.Popen(bridge("sim", "--listen", f"udpin:127.0.0.1:{port}",
                                       "--port-file", str(pf), *extra),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        sim = Sim(proc)
        try:
            wait_ready(proc, pf, "sim")
        except BaseException:
            _stop(proc, sim)
            raise
    try:
        yield sim
    finally:
        _stop(proc, sim)


def _stop(proc: subprocess.Popen[str], sim: Sim) -> None:
    """SIGTERM (SIGKILL after 10 s), and its output on ``sim``."""
    if proc.poll() is None:
        proc.terminate()
    try:
        sim.stdout, sim.stderr = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        sim.stdout, sim.stderr = proc.communicate()
    sim.returncode = proc.returncode


def fly(port: int, design: Path, *extra: str, timeout: float = 60.0
        ) -> subprocess.CompletedProcess[str]:
    return subprocess.run(bridge("fly", "--design", str(design), "--connect",
                                 f"udpout:127.0.0.1:{port}", *extra),
                          capture_output=True, text=True, timeout=timeout, check=False)


@contextlib.contextmanager
def running_relay(vport: int, rport: int, *impairments: str) -> Iterator[Sim]:
    """A relay process from udpin:127.0.0.1:RPORT to the vehicle on VPORT, stopped at the
    end (continued first if a test stopped it); its output is on the returned object."""
    import signal

    with _port_file() as pf:
        proc = subprocess.Popen(bridge("relay", "--listen", f"udpin:127.0.0.1:{rport}", "--to",
                                       f"127.0.0.1:{vport}", "--port-file", str(pf),
                                       *impairments),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        relay = Sim(proc)
        try:
            wait_ready(proc, pf, "relay")
        except BaseException:
            _stop(proc, relay)
            raise
    try:
        yield relay
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGCONT)
            proc.terminate()
        relay.stdout, relay.stderr = proc.communicate(timeout=10)
        relay.returncode = proc.returncode
