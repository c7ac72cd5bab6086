"""``sitl-bridge fly``: the torque streamer flying a design against a vehicle."""

from __future__ import annotations

import argparse
import csv
import signal
import sys
from typing import Any

from ..api import core as api
from ..errors import LinkError
from ..procs import place
from .common import (
    _SIGNING_HELP,
    EXIT_OK,
    _cpu_arg,
    _key,
    _parse_init,
    _raise_interrupt,
    _serial,
    _serial_args,
)

__all__ = ["add_parsers"]


def _cmd_fly(args: argparse.Namespace) -> int:
    from ..params.guard import failed_certificate

    design = api.load_design(args.design)
    why = failed_certificate(design)
    if why is not None:
        print(f"sitl-bridge fly: warning: {args.design}: the design's certificate FAILED "
              f"({why}): the flight shows what these gains do, not a certified design",
              file=sys.stderr, flush=True)
    init = _parse_init(args.init)
    if not (0 < args.rate_hz <= 2000):
        raise LinkError(f"--rate-hz {args.rate_hz} is outside (0, 2000]")
    if args.duration <= 0:
        raise LinkError(f"--duration {args.duration} must be positive")
    if args.telemetry_timeout <= 0:
        raise LinkError(f"--telemetry-timeout {args.telemetry_timeout} must be positive (s)")
    with api.connect(args.connect, signing_key=_key(args), **_serial(args)) as conn:
        place(args.cpu, conn.link.endpoint.port)
        signal.signal(signal.SIGTERM, _raise_interrupt)
        recorded: list[int] = []
        try:
            flight = api.fly_design(
                design, conn, mode=args.mode, duration_s=args.duration, init_rad=init,
                rate_hz=args.rate_hz, record=args.record or None,
                flush_interval_s=args.flush_interval, metadata={"init_rad": args.init},
                upload_params=not args.no_upload, heartbeat_timeout_s=args.heartbeat_timeout,
                telemetry_timeout_s=args.telemetry_timeout,
                excitation=0.0 if args.no_excitation else None,
                resets=() if args.no_resets else None,
                progress=lambda m: print(f"  {m}", file=sys.stderr, flush=True),
                on_recorded=lambda _p, n: recorded.append(n))
        finally:
            print(conn.counters(), file=sys.stderr)
            for n in recorded:  # after the counters, as before the API existed
                print(f"flight recorded to {args.record} ({n} messages)", file=sys.stderr)
    res = flight.result
    print(res.summary())
    if args.trace:
        with open(args.trace, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["t_s", "phi_rad", "p_rad_s", "theta_rad", "q_rad_s", "psi_rad",
                        "r_rad_s"])
            for t, x in zip(res.t_s, res.x, strict=True):
                w.writerow([f"{t:.6f}", *(f"{v:.9g}" for v in x)])
        print(f"trace written to {args.trace}")
    return EXIT_OK


def add_parsers(sub: Any) -> None:
    """Add the parser of ``fly`` to the ``sitl-bridge`` subcommands."""
    f = sub.add_parser("fly", help="fly a design against a MAVLink vehicle")
    f.add_argument("--design", required=True)
    f.add_argument("--connect", default="udpout:127.0.0.1:14560")
    _serial_args(f)
    f.add_argument("--mode", choices=("offboard", "onboard"), default="offboard")
    f.add_argument("--duration", type=float, default=10.0, help="simulated seconds")
    f.add_argument("--init", default="0.3,-0.2,0.1", help="initial roll,pitch,yaw (rad)")
    f.add_argument("--rate-hz", type=float, default=250.0)
    f.add_argument("--record", help="record the flight to this MCAP file")
    f.add_argument("--flush-interval", type=float, default=1.0,
                   help="longest time between recorded chunks reaching the disk, s")
    f.add_argument("--no-upload", action="store_true",
                   help="onboard: fly the vehicle's current parameters (do not upload K)")
    f.add_argument("--no-excitation", action="store_true",
                   help="offboard, recorded: do not add the known 0.5 %% PRBS excitation that "
                   "lets check-log resolve the poles")
    f.add_argument("--no-resets", action="store_true",
                   help="recorded: one transient from --init, not four (further resets to "
                   "set initial conditions at equal shares of the flight)")
    f.add_argument("--trace", help="write the received states to this CSV")
    f.add_argument("--heartbeat-timeout", type=float, default=5.0)
    f.add_argument("--telemetry-timeout", type=float, default=1.0,
                   help="stop streaming when ATTITUDE is stale this long, s (a link outage "
                   "shorter than this is ridden out; the vehicle fails safe meanwhile)")
    f.add_argument("--signing-key", metavar="FILE", help=_SIGNING_HELP)
    f.add_argument("--cpu", type=_cpu_arg, help="pin to this CPU, or 'any' (default: the "
                   "CPU a lockstep vehicle on that port picks, so both share one core)")
    f.set_defaults(func=_cmd_fly)
