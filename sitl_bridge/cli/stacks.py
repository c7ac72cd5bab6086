"""``sitl-bridge autopilot``: a design flown and checked on real PX4 or ArduPilot SITL."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from ..api import core as api
from ..errors import LinkError
from .common import _serial, _serial_args

__all__ = ["add_parsers"]


def _cmd_autopilot(args: argparse.Namespace) -> int:
    from ..stacks.autopilot import EXIT_CODES, run_autopilot
    from ..stacks.launch import install_signal_handlers

    if not (math.isfinite(args.rate_p_scale) and 0 < args.rate_p_scale <= 10):
        raise LinkError(f"--rate-p-scale {args.rate_p_scale} must be in (0, 10]")
    overrides = {}
    for text in args.param:
        name, sep, value = text.partition("=")
        try:
            overrides[name.strip()] = float(value)
        except ValueError:
            raise LinkError(f"--param {text!r}: give NAME=VALUE with a number") from None
        if not sep or not name.strip() or not math.isfinite(overrides[name.strip()]):
            raise LinkError(f"--param {text!r}: give NAME=VALUE with a finite number")
    design = api.load_design(args.design)
    install_signal_handlers()
    if args.connect is not None:
        from ..link.transport import parse_url

        parse_url(args.connect)  # a malformed URL says so before anything starts
    verdict, summary = run_autopilot(
        args.stack, design, Path(args.out), sitl=args.sitl, rate_p_scale=args.rate_p_scale,
        overrides=overrides, connect=args.connect, link_options=_serial(args),
        stock=args.stock,
        say=lambda m: print(f"  {m}", file=sys.stderr, flush=True))
    for ax in summary["axes"]:
        i, p = ax["identified_dominant"], ax["predicted_dominant"]
        print(f"{ax['axis']:<6} identified {i[0]:.3f}{i[1]:+.3f}i  predicted {p[0]:.3f}"
              f"{p[1]:+.3f}i  distance {ax['distance']:.3f} (sigma {ax['sigma']:.3f})  "
              f"{ax['verdict']}; design's poles {ax['promise']} (lag only "
              f"{ax['lag_only_distance']:.3f} away)")
    print(f"verdict: {verdict} ({args.stack}; summary in {Path(args.out) / 'summary.json'})")
    return EXIT_CODES[verdict]


def add_parsers(sub: Any) -> None:
    """Add the parser of ``autopilot`` to the ``sitl-bridge`` subcommands."""
    ap = sub.add_parser("autopilot", help="fly a design on a real PX4 or ArduPilot SITL, "
                        "record it and check its poles")
    ap.add_argument("--stack", choices=("px4", "ardupilot"), required=True)
    ap.add_argument("--design", required=True)
    ap.add_argument("--out", required=True, help="folder for summary.json, MCAP and logs")
    ap.add_argument("--sitl", help="folder holding px4/ and ardupilot/ (default: "
                    "$MAVQUAD_SITL_DIR, else <repo>/../shared/sitl)")
    ap.add_argument("--connect", metavar="URL",
                    help="fly a vehicle already running there (a SITL started elsewhere, a "
                    "serial port) instead of starting one: it is ARMED and flies the check "
                    "manoeuvre; nothing of its physics or logging is changed")
    _serial_args(ap)
    ap.add_argument("--stock", action="store_true",
                    help="start the stack with its stock parameters and upload only the "
                         "design's export (PX4: plus the design's airframe through SIH_* "
                         "unless it is SIH's own quad); the verdict then says whether the "
                         "design holds on the vehicle a user flies")
    ap.add_argument("--rate-p-scale", type=float, default=1.0,
                    help="scale the uploaded rate P gains (rehearse a mistuned vehicle)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="upload this value too (replaces the exported one; repeatable)")
    ap.set_defaults(func=_cmd_autopilot)
