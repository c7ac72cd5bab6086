"""The ``sitl-bridge`` command: sim, fly, params, check-log, log, relay, fuzz, campaign,
autopilot, demo.

Thin: parsing, printing and exit codes; the work is behind the public API
(:mod:`sitl_bridge`, i.e. :mod:`sitl_bridge.api.core`, :mod:`sitl_bridge.api.logs`). The commands
live in :mod:`sitl_bridge.cli.run`, :mod:`sitl_bridge.cli.params` and
:mod:`sitl_bridge.cli.logs`. Exit codes: 0 done; 1 a pole check FAILed; 2 bad input (one line
naming the culprit); 3 no vehicle heartbeat; 4 the link failed (mid-flight, mid-upload); 5 the
vehicle refused a command or parameter; 6 the flight record could not be written (a full
disk); 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from .. import __version__
from ..errors import BridgeError, LinkTimeout, RecordingError, VehicleRefused
from .common import (
    _EXIT_WITH_PARENT_HELP,
    _SIGNING_HELP,
    CPU_ANY,
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT_S,
    EXIT_INPUT,
    EXIT_LINK,
    EXIT_NO_VEHICLE,
    EXIT_OK,
    EXIT_RECORD,
    EXIT_REFUSED,
    _cpu_arg,
    _lockstep_cpu,
    _Parser,
)
from .logs import EXIT_INCONCLUSIVE, _cmd_check_log, _cmd_log, _log_import, _log_info
from .params import _cmd_params, _params_download, _params_export, _params_upload
from .run import _cmd_autopilot, _cmd_campaign, _cmd_demo, _cmd_fly, _cmd_fuzz, _cmd_relay, _cmd_sim

__all__ = ["build_parser", "main", "CPU_ANY", "DEFAULT_TIMEOUT_S", "DEFAULT_RETRIES",
           "EXIT_OK", "EXIT_INPUT", "EXIT_NO_VEHICLE", "EXIT_LINK", "EXIT_REFUSED",
           "EXIT_RECORD", "EXIT_INCONCLUSIVE", "_lockstep_cpu"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sitl-bridge``."""
    p = _Parser(prog="sitl-bridge", description="Carry a mavquad design into MAVLink stacks")
    p.add_argument("--version", action="version", version=f"sitl-bridge {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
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
    f = sub.add_parser("fly", help="fly a design against a MAVLink vehicle")
    f.add_argument("--design", required=True)
    f.add_argument("--connect", default="udpout:127.0.0.1:14560")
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
    pp = sub.add_parser("params", help="export, upload and download parameters")
    psub = pp.add_subparsers(dest="params_command", required=True, parser_class=_Parser)
    pe = psub.add_parser("export", help="write a design's gains as PX4 or ArduPilot parameters")
    pe.add_argument("design")
    pe.add_argument("--flavor", choices=("px4", "ardupilot"), default="px4")
    pe.add_argument("-o", "--output", required=True, help="FILE.params (QGC) or FILE.parm")
    pe.add_argument("--strict", action="store_true", help="out-of-range values are errors")
    pe.set_defaults(func=_cmd_params, params_func=_params_export)
    pu = psub.add_parser("upload", help="set parameters on a vehicle, verified, with rollback")
    pu.add_argument("file")
    pu.add_argument("--connect", default="udpout:127.0.0.1:14560")
    pu.add_argument("--design", help="the design the file flies (checked before sending)")
    pu.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, help="per request, s")
    pu.add_argument("--retries", type=int, default=DEFAULT_RETRIES,
                    help="tries per request (a dead link is declared after timeout x retries)")
    pu.add_argument("--signing-key", metavar="FILE", help=_SIGNING_HELP)
    pu.add_argument("--force", action="store_true",
                    help="upload even outside the certified box or without --design")
    pu.set_defaults(func=_cmd_params, params_func=_params_upload)
    pu.add_argument("--allow-out-of-range", action="store_true",
                    help="upload values outside the stack's documented ranges (the real "
                    "stacks accept them; refused by default)")
    pd = psub.add_parser("download", help="read every parameter into a file")
    pd.add_argument("--connect", default="udpout:127.0.0.1:14560")
    pd.add_argument("-o", "--output", required=True)
    pd.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S)
    pd.add_argument("--retries", type=int, default=DEFAULT_RETRIES)
    pd.add_argument("--signing-key", metavar="FILE", help=_SIGNING_HELP)
    pd.add_argument("--heartbeat-timeout", type=float, default=5.0)
    pd.set_defaults(func=_cmd_params, params_func=_params_download)
    ck = sub.add_parser("check-log", help="identify a flight's poles and compare with its design")
    ck.add_argument("file")
    ck.add_argument("--design", help="compare with this design instead of the recorded one")
    ck.add_argument("--json", action="store_true")
    ck.add_argument("--plot", help="write designed vs identified poles to this PNG")
    ck.add_argument("--airframe", help="airframe TOML of the vehicle that flew a real-stack "
                    "log (default: the design's, else Table I)")
    ck.set_defaults(func=_cmd_check_log)
    lg = sub.add_parser("log", help="inspect or import flight logs")
    lsub = lg.add_subparsers(dest="log_command", required=True, parser_class=_Parser)
    li = lsub.add_parser("info", help="duration, channels, design, clean close")
    li.add_argument("file")
    li.set_defaults(func=_cmd_log, log_func=_log_info)
    lim = lsub.add_parser("import", help="convert a PX4 .ulg, ArduPilot .bin or MAVLink "
                          ".tlog to MCAP (format by content)")
    lim.add_argument("file")
    lim.add_argument("-o", "--output", required=True)
    lim.add_argument("--design", help="attach this design to the log")
    lim.add_argument("--airframe", help="airframe TOML: controller output in N m too")
    lim.set_defaults(func=_cmd_log, log_func=_log_import)
    rl = sub.add_parser("relay", help="a fault-injecting UDP relay to rehearse bad links")
    rl.add_argument("--listen", default="udpin:127.0.0.1:14570")
    rl.add_argument("--to", default="127.0.0.1:14560", help="the vehicle's HOST:PORT")
    rl.add_argument("--loss", type=float, default=0.0, help="probability a datagram is lost")
    rl.add_argument("--delay-ms", type=float, default=0.0)
    rl.add_argument("--jitter-ms", type=float, default=0.0, help="uniform +- around the delay")
    rl.add_argument("--duplicate", type=float, default=0.0)
    rl.add_argument("--reorder", type=float, default=0.0)
    rl.add_argument("--seed", type=int, default=0)
    rl.add_argument("--blackout", action="append", default=[], metavar="START:DURATION",
                    help="drop everything for DURATION s from START s after start (repeatable)")
    rl.add_argument("--fuzz-down", type=int, default=0, metavar="N",
                    help="inject N hostile frames towards the client, as from the vehicle")
    rl.add_argument("--fuzz-up", type=int, default=0, metavar="N",
                    help="inject N hostile frames towards the vehicle")
    rl.add_argument("--fuzz-rate", type=float, default=10_000.0,
                    help="frames/s injected, at most (a busy relay sends fewer)")
    rl.add_argument("--port-file", help="write the port bound by --listen here")
    rl.add_argument("--fuzz-after", type=float, default=0.0,
                    help="start injecting this many s after the first client datagram")
    rl.add_argument("--exit-with-parent", action="store_true", help=_EXIT_WITH_PARENT_HELP)
    rl.set_defaults(func=_cmd_relay)
    fz = sub.add_parser("fuzz", help="throw seeded hostile MAVLink frames at a vehicle")
    fz.add_argument("--connect", default="udpout:127.0.0.1:14560", help="the vehicle")
    fz.add_argument("--frames", type=int, default=100_000)
    fz.add_argument("--seed", type=int, default=0)
    fz.add_argument("--kinds", help="comma-separated subset of the frame kinds (default: all)")
    fz.set_defaults(func=_cmd_fuzz)
    cp = sub.add_parser("campaign", help="many lockstep flights over a sampled uncertainty set, "
                        "on Dask, with a fleet report")
    cp.add_argument("--design", required=True)
    cp.add_argument("--flights", type=int, default=20)
    cp.add_argument("--vary", default="certified",  # sitl_bridge.campaign.vary.DEFAULT_SPEC
                    help="default: certified, the design's certified physical set; "
                    "'certified*F' is that set F times as wide; or NAME=P%% or NAME=LO:HI, "
                    "comma-separated; names: ixx iyy izz arm omega_r noise lag loss (see "
                    "sitl_bridge.campaign.vary)")
    cp.add_argument("--seed", type=int, default=0)
    cp.add_argument("--sampler", choices=("lhs", "sobol"), default="lhs")
    cp.add_argument("--scheduler", help="tcp://HOST:8786 of a running Dask scheduler "
                    "(default: a LocalCluster here; 'none': a plain loop, no Dask)")
    cp.add_argument("--workers", type=int, help="LocalCluster workers (default: one per CPU)")
    cp.add_argument("--out", default="out/campaign")
    cp.add_argument("--duration", type=float, default=10.0, help="simulated s per flight")
    cp.add_argument("--init", default="0.3,-0.2,0.1", help="initial roll,pitch,yaw (rad)")
    cp.add_argument("--timeout", type=float, default=120.0, help="wall s per flight")
    cp.add_argument("--connect-timeout", type=float, default=10.0,
                    help="s to reach --scheduler")
    cp.add_argument("--no-pin", action="store_true",
                    help="do not pin each worker's flights to the CPU of its slot number")
    cp.add_argument("--cold", action="store_true",
                    help="start a vehicle and a streamer for every flight (default: warm "
                    "workers keep theirs across loss-free flights)")
    cp.set_defaults(func=_cmd_campaign)
    ap = sub.add_parser("autopilot", help="fly a design on a real PX4 or ArduPilot SITL, "
                        "record it and check its poles")
    ap.add_argument("--stack", choices=("px4", "ardupilot"), required=True)
    ap.add_argument("--design", required=True)
    ap.add_argument("--out", required=True, help="folder for summary.json, MCAP and logs")
    ap.add_argument("--sitl", help="folder holding px4/ and ardupilot/ (default: "
                    "$MAVQUAD_SITL_DIR, else <repo>/../shared/sitl)")
    ap.add_argument("--rate-p-scale", type=float, default=1.0,
                    help="scale the uploaded rate P gains (rehearse a mistuned vehicle)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="upload this value too (replaces the exported one; repeatable)")
    ap.set_defaults(func=_cmd_autopilot)
    dm = sub.add_parser("demo", help="design, export, fly twice, record, check, report")
    dm.add_argument("--out", default="out")
    dm.set_defaults(func=_cmd_demo)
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

