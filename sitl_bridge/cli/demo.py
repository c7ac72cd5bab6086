"""``sitl-bridge demo``: design, export, fly twice, record, check, report."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

from .common import (
    EXIT_OK,
    _raise_interrupt,
)

__all__ = ["add_parsers"]


def _cmd_demo(args: argparse.Namespace) -> int:
    from ..demo import run_demo

    out = Path(args.out)
    signal.signal(signal.SIGTERM, _raise_interrupt)  # stop and clean up, as on Ctrl-C
    try:
        res = run_demo(out, lambda m: print(f"sitl-bridge demo: {m}", file=sys.stderr,
                                            flush=True))
    except RuntimeError as exc:  # a step that failed says which and why, in one line
        print(f"sitl-bridge demo: error: {exc}", file=sys.stderr)
        return 1
    for mode, f in res["flights"].items():
        print(f"{mode}: {f['summary']}")
        print(f"{mode}: pole check {f['check'].verdict}")
    print(f"done in {res['seconds']:.1f} s; everything is in {out}/:")
    for what, path in res["files"].items():
        print(f"  {what:<20} {path}")
    ok = all(f["check"].verdict == "PASS" for f in res["flights"].values())
    return EXIT_OK if ok else 1


def add_parsers(sub: Any) -> None:
    """Add the parser of ``demo`` to the ``sitl-bridge`` subcommands."""
    dm = sub.add_parser("demo", help="design, export, fly twice, record, check, report")
    dm.add_argument("--out", default="out")
    dm.set_defaults(func=_cmd_demo)
