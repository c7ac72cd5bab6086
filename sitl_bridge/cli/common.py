"""What the ``sitl-bridge`` commands share: exit codes, the parser class, signals, CPU
placement, the signing-key option (internal to the CLI)."""

from __future__ import annotations

import argparse
import os
import signal
import threading
import time
from typing import Any

from ..errors import LinkError
from ..procs import CPU_ANY

EXIT_OK, EXIT_INPUT, EXIT_NO_VEHICLE, EXIT_LINK, EXIT_REFUSED = 0, 2, 3, 4, 5
EXIT_RECORD = 6
# as sitl_bridge.params.upload (not imported: startup)
DEFAULT_TIMEOUT_S, DEFAULT_RETRIES = 0.25, 20
_SIGNING_HELP = ("MAVLink 2 signing: a 32-byte key file, or a file with a passphrase "
                 "(SHA-256, as MAVProxy)")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> Any:
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see --help)\n")


class _Stop:
    """SIGINT/SIGTERM set a flag the loops poll; the process then ends cleanly."""

    def __init__(self) -> None:
        self.flag = False
        signal.signal(signal.SIGINT, self._set)
        signal.signal(signal.SIGTERM, self._set)

    def _set(self, _signum: int, _frame: Any) -> None:
        self.flag = True

    def __call__(self) -> bool:
        return self.flag


#: How often ``--exit-with-parent`` looks at the parent, s.
PARENT_POLL_S = 0.5
_EXIT_WITH_PARENT_HELP = ("stop, as on SIGTERM, once the process that started this one has "
                          "exited (for processes a script starts: a killed script leaves none "
                          "behind)")


def _exit_with_parent(poll_s: float = PARENT_POLL_S) -> None:
    """Send this process SIGTERM once its parent has exited (it is then given another parent:
    its parent process id changes), looked at every ``poll_s`` s by a daemon thread. Call it
    after the SIGTERM handler is installed (:class:`_Stop`), so the stop is the clean one."""
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _cpu_arg(text: str) -> int:
    if text == "any":
        return CPU_ANY
    try:
        cpu = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give a CPU number or 'any'") from None
    if cpu < 0:
        raise argparse.ArgumentTypeError(f"{cpu}: a CPU number is 0 or more")
    return cpu


def _raise_interrupt(_signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt


def _key(args: argparse.Namespace) -> bytes | None:
    """The signing key named by ``--signing-key`` (None without one)."""
    from ..link.transport import load_signing_key

    path = getattr(args, "signing_key", None)
    return None if path is None else load_signing_key(path)


def _serial_args(p: argparse.ArgumentParser) -> None:
    """``--baud`` and ``--rtscts``, for a ``--connect`` that names a serial device."""
    p.add_argument("--baud", type=int, help="serial rate when --connect names a device "
                   "without one (default 115200 for /dev/ttyACM*, a USB flight controller; "
                   "57600 otherwise, a telemetry radio)")
    p.add_argument("--rtscts", action="store_true",
                   help="RTS/CTS hardware flow control on the serial device")


def _serial(args: argparse.Namespace) -> dict[str, Any]:
    """The ``--baud`` / ``--rtscts`` options as :func:`sitl_bridge.connect`'s keywords."""
    return {"baud": getattr(args, "baud", None), "rtscts": getattr(args, "rtscts", False)}


def _write_port(path: str, port: int | str) -> None:
    """Say which port was bound (``--listen ...:0``), or which device a radio made, atomically:
    a reader sees all or none."""
    tmp = f"{path}.tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(f"{port}\n")
    os.replace(tmp, path)



def _parse_init(text: str) -> tuple[float, float, float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise LinkError(f"--init {text!r}: give roll,pitch,yaw in rad, e.g. 0.3,-0.2,0.1") from None
    if len(vals) != 3:
        raise LinkError(f"--init {text!r}: give exactly three angles roll,pitch,yaw (rad)")
    return vals[0], vals[1], vals[2]

