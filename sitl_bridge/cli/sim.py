"""``sitl-bridge sim``: our simulated MAVLink quadrotor, on the command line."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from ..errors import LinkError
from ..procs import place
from .common import (
    _EXIT_WITH_PARENT_HELP,
    _SIGNING_HELP,
    EXIT_OK,
    _cpu_arg,
    _exit_with_parent,
    _key,
    _Stop,
    _write_port,
)

__all__ = ["add_parsers"]


def _cmd_sim(args: argparse.Namespace) -> int:
    from mavquad.airframe import Airframe, load_airframe
    from mavquad.errors import MavquadError

    from ..link.transport import open_link
    from ..sim import Vehicle, VehicleConfig

    try:
        af = Airframe.paper() if args.airframe is None else load_airframe(args.airframe)
    except MavquadError as exc:
        raise LinkError(str(exc)) from None
    if args.physics_hz < 50 or args.physics_hz > 20000:
        raise LinkError(f"--physics-hz {args.physics_hz} is outside 50-20000")
    key = _key(args)
    links = [open_link(args.listen, source_system=1, source_component=1, signing_key=key)]
    try:
        links += [open_link(url, source_system=1, source_component=1, signing_key=key)
                  for url in args.gcs]
    except LinkError:
        for lk in links:
            lk.close()
        raise
    if args.lockstep_timeout_ms < 0:
        raise LinkError(f"--lockstep-timeout-ms {args.lockstep_timeout_ms} must be >= 0")
    cfg = VehicleConfig(af, args.flavor, args.physics_hz, args.lockstep, args.seed,
                        args.noise == "default", args.lockstep_timeout_ms / 1000.0,
                        strict_params=args.strict_params)
    veh = Vehicle(cfg, links)
    bound = int(links[0].sock.getsockname()[1])
    try:
        place(args.cpu, bound if args.lockstep else None)
    except LinkError:
        for lk in links:
            lk.close()
        raise
    for text in args.param:
        name, sep, value = text.partition("=")
        why = "give NAME=VALUE" if not sep else ""
        if not why:
            try:
                i = veh.params.index.get(name.strip())
                if i is None:
                    why = f"unknown parameter {name.strip()!r}"
                else:
                    why = veh.params.set(name.strip(), float(value),
                                         veh.params.defs[i].ptype)
            except ValueError:
                why = f"{value!r} is not a number"
        if why:
            for lk in links:
                lk.close()
            raise LinkError(f"--param {text!r}: {why}")
    stop = _Stop()
    if args.exit_with_parent:
        _exit_with_parent()
    if args.port_file:  # written last: bound, configured and stopping cleanly on SIGTERM
        _write_port(args.port_file, bound)
    print(f"sitl-bridge sim: {args.flavor} quadrotor on {', '.join([args.listen, *args.gcs])} "
          f"({'lockstep' if args.lockstep else 'real time'}, {args.physics_hz} Hz physics"
          f"{', signed' if key else ''})",
          file=sys.stderr, flush=True)
    try:
        veh.run(stop)
    finally:
        if args.stats:
            lat = sorted(veh.stats.latency_us)
            st = veh.stats
            Path(args.stats).write_text(json.dumps({
                "sim_s": veh.t_s, "steps": st.steps, "setpoints": st.setpoints,
                "bad_setpoints": st.bad_setpoints, "stale_setpoints": st.stale_setpoints,
                "commands": st.commands, "params_set": st.params_set,
                "params_refused": st.params_refused, "failsafes": st.failsafes,
                "handler_errors": st.handler_errors, "bad_frames": veh.bad_frames,
                "held_periods": st.held_periods,
                "datagrams_rx": sum(lk.datagrams_rx for lk in links),
                "signing": {k: sum(getattr(lk.signing_stats, k) for lk in links)
                            for k in ("unsigned", "bad_signature", "replayed", "accepted")},
                "state_finite": all(math.isfinite(v) for v in veh.state),
                "latency_us": lat}) + "\n")
        print(veh.summary(), flush=True)
        for lk in links:
            lk.close()
    return EXIT_OK


def add_parsers(sub: Any) -> None:
    """Add the parser of ``sim`` to the ``sitl-bridge`` subcommands."""
    s = sub.add_parser("sim", help="run the simulated MAVLink quadrotor")
    s.add_argument("--listen", default="udpin:127.0.0.1:14560",
                   help="the API link (the bridge, scripts)")
    s.add_argument("--gcs", action="append", default=[],
                   help="a ground-station link, e.g. udpout:127.0.0.1:14550 for QGroundControl "
                   "or udpin:127.0.0.1:14550 for MAVProxy --master=udpout:...; repeatable")
    s.add_argument("--airframe", help="airframe TOML (default: Table I)")
    s.add_argument("--physics-hz", type=int, default=1000)
    s.add_argument("--lockstep", action="store_true",
                   help="advance one control period per received setpoint")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--noise", choices=("default", "none"), default="default")
    s.add_argument("--flavor", choices=("px4", "ardupilot"), default="px4")
    s.add_argument("--stats", help="write run statistics (JSON) here at exit")
    s.add_argument("--signing-key", metavar="FILE", help=_SIGNING_HELP)
    s.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="start with this parameter value (repeatable), e.g. SIM_NOISE_ATT=0.002")
    s.add_argument("--port-file", help="write the port bound by --listen here (use port 0 to "
                   "let the system choose a free one)")
    s.add_argument("--lockstep-timeout-ms", type=float, default=0.0,
                   help="lockstep: after this much silence advance one period holding the last "
                   "setpoint, as a lost packet does (0: wait for every tick)")
    s.add_argument("--strict-params", action="store_true",
                   help="refuse PARAM_SET values outside the documented ranges, and NaN/inf "
                   "(default: accept what the flavor's real stack accepts)")
    s.add_argument("--cpu", type=_cpu_arg, help="pin to this CPU, or 'any' (default in "
                   "lockstep: the CPU the streamer picks too, from the port: both on one core)")
    s.add_argument("--exit-with-parent", action="store_true", help=_EXIT_WITH_PARENT_HELP)
    s.set_defaults(func=_cmd_sim)
