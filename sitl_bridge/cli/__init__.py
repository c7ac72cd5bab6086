"""The ``sitl-bridge`` command: sim, fly, params, check-log, log, relay, fuzz, campaign,
autopilot, demo.

Thin: parsing, printing and exit codes; the work is behind the public API
(:mod:`sitl_bridge`, i.e. :mod:`sitl_bridge.api.core`, :mod:`sitl_bridge.api.logs`). Each
command group is a module that adds its own parsers (``add_parsers``) and runs its commands:
:mod:`.sim`, :mod:`.fly`, :mod:`.params`, :mod:`.logs` (check-log, log), :mod:`.links`
(relay, fuzz), :mod:`.campaign`, :mod:`.stacks` (autopilot), :mod:`.demo`; :mod:`.common`
holds what they share. Exit codes: 0 done; 1 a pole check FAILed; 2 bad input (one line
naming the culprit); 3 no vehicle heartbeat; 4 the link failed (mid-flight, mid-upload); 5 the
vehicle refused a command or parameter; 6 the flight record could not be written (a full
disk); 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from ..errors import BridgeError, LinkTimeout, RecordingError, VehicleRefused
from ..procs import CPU_ANY
from ..version import __version__
from . import campaign, demo, fly, links, logs, params, sim, stacks
from .common import (
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT_S,
    EXIT_INPUT,
    EXIT_LINK,
    EXIT_NO_VEHICLE,
    EXIT_OK,
    EXIT_RECORD,
    EXIT_REFUSED,
    _Parser,
)
from .logs import EXIT_INCONCLUSIVE

__all__ = ["build_parser", "main", "CPU_ANY", "DEFAULT_TIMEOUT_S", "DEFAULT_RETRIES",
           "EXIT_OK", "EXIT_INPUT", "EXIT_NO_VEHICLE", "EXIT_LINK", "EXIT_REFUSED",
           "EXIT_RECORD", "EXIT_INCONCLUSIVE"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sitl-bridge``."""
    p = _Parser(prog="sitl-bridge", description="Carry a mavquad design into MAVLink stacks")
    p.add_argument("--version", action="version", version=f"sitl-bridge {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    # one module per command group adds its parsers, in the order `--help` lists them
    for group in (sim, fly, params, logs, links, campaign, stacks, demo):
        group.add_parsers(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sitl-bridge``; returns the exit code."""
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print(f"sitl-bridge {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`| head`): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except (BridgeError, OSError) as exc:
        if isinstance(exc, BridgeError):
            text = str(exc)
        else:
            text = f"{exc.filename or ''}: {exc.strerror}"
        print(f"sitl-bridge {args.command}: error: {text}", file=sys.stderr)
        return _exit_code(exc)


def _exit_code(exc: BaseException) -> int:
    """The exit code of an error: which failure it was, for scripts."""
    if isinstance(exc, RecordingError):
        return EXIT_RECORD
    if isinstance(exc, LinkTimeout):
        return EXIT_NO_VEHICLE if "no heartbeat" in str(exc) else EXIT_LINK
    if isinstance(exc, VehicleRefused):
        return EXIT_REFUSED
    if isinstance(exc, BridgeError):
        return EXIT_INPUT
    return EXIT_LINK

