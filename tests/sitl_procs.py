"""Helpers that start the real `sitl-bridge` processes on loopback for integration tests."""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path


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


@contextlib.contextmanager
def running_sim(port: int, *extra: str) -> Iterator[Sim]:
    """A vehicle process on udpin:127.0.0.1:PORT, stopped with SIGTERM at the end."""
    proc = subprocess.Popen(bridge("sim", "--listen", f"udpin:127.0.0.1:{port}", *extra),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sim = Sim(proc)
    try:
        time.sleep(0.8)  # imports and bind
        if proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f"sim exited early: {err}")
        yield sim
    finally:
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
    import os
    import signal

    proc = subprocess.Popen(bridge("relay", "--listen", f"udpin:127.0.0.1:{rport}", "--to",
                                   f"127.0.0.1:{vport}", *impairments),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    relay = Sim(proc)
    try:
        time.sleep(0.5)
        yield relay
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGCONT)
            proc.terminate()
        relay.stdout, relay.stderr = proc.communicate(timeout=10)
        relay.returncode = proc.returncode
