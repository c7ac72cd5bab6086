"""``sitl-bridge check-log`` and ``log info|import``: parsing and printing over
:mod:`sitl_bridge.api.logs`."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ..api import core as api
from .common import EXIT_INPUT, EXIT_OK, _Parser

#: check-log's exit code when the log cannot decide (0 PASS, 1 FAIL, 2 unusable input).
EXIT_INCONCLUSIVE = 3


def _cmd_check_log(args: argparse.Namespace) -> int:
    from ..api.logs import check_log
    from ..check.poles import CheckResult
    from ..check.report import format_table
    from ..logs.realcheck import format_real

    design = api.load_design(args.design) if args.design else None
    lc = check_log(args.file, design=design, airframe=args.airframe)
    if not isinstance(lc.result, CheckResult):  # a real stack's log
        if args.plot and lc.plottable:
            lc.plot(args.plot)
        elif args.plot:
            print(f"sitl-bridge check-log: no plot written: {lc.verdict}, nothing identified",
                  file=sys.stderr)
        print(json.dumps(lc.to_json(), indent=2) if args.json else format_real(lc.result))
    else:
        for w in lc.warnings:
            print(f"sitl-bridge check-log: warning: {w}", file=sys.stderr)
        if args.plot:
            lc.plot(args.plot)
        print(json.dumps(lc.to_json(), indent=2) if args.json else format_table(lc.result))
    return {"PASS": EXIT_OK, "FAIL": 1}.get(lc.verdict, EXIT_INCONCLUSIVE)


def _cmd_log(args: argparse.Namespace) -> int:
    return int(args.log_func(args))


def _log_loop(args: argparse.Namespace) -> int:
    """``log loop FILE``: each element of the stack's loop against its own log; exit 0 when
    every checkable element is explained, 1 when one is not, 3 when none could be checked."""
    from dataclasses import asdict

    from ..logs.loopcheck import EXPLAINED, NOT_EXPLAINED, check_loop_elements

    checks = check_loop_elements(args.file)
    if args.json:
        print(json.dumps([asdict(c) for c in checks], indent=2))
    else:
        print(f"{'stack':<10}{'element':<22}{'axis':<7}{'residual':>10}{'fitted':>12}"
              f"{'logged':>12}  verdict")
        for c in checks:
            print(f"{c.stack:<10}{c.element:<22}{c.axis:<7}{c.residual_rel:>10.2g}"
                  f"{c.fitted:>12.6g}{c.logged:>12.6g}  {c.verdict}"
                  + (f" ({c.note})" if c.verdict != EXPLAINED and c.note else ""))
    kinds = {c.verdict for c in checks}
    if NOT_EXPLAINED in kinds:
        return 1
    return EXIT_OK if EXPLAINED in kinds else EXIT_INCONCLUSIVE


def _log_info(args: argparse.Namespace) -> int:
    from ..check.poles import LogError
    from ..logs.convert import load_flight_log

    try:
        log, facts = load_flight_log(args.file)
    except LogError as exc:
        print(f"sitl-bridge log info: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    clean = ("closed cleanly" if log.closed_cleanly else
             f"NOT closed cleanly (read {log.recovered_bytes} of {log.total_bytes} bytes)")
    vspan = float(log.t_state_s[-1] - log.t_state_s[0]) if log.t_state_s.size else 0.0
    print(f"{log.path}: {log.duration_s:.2f} s of log time ({vspan:.2f} s of vehicle time), "
          f"{sum(log.counts.values())} messages, {clean}")
    print(f"{'channel':<36}{'messages':>10}{'rate (Hz, log time)':>21}")
    for topic in sorted(log.counts):
        # a channel whose messages carry no time (a log without time stamps) has no rate
        span = (log.last_ns.get(topic, 0) - log.first_ns.get(topic, 0)) / 1e9
        rate = (log.counts[topic] - 1) / span if span > 0 else 0.0
        print(f"{topic:<36}{log.counts[topic]:>10}{rate:>21.1f}")
    d = log.metadata.get("mavquad.design")
    if d:
        print(f"design {d.get('design_hash', '?')[:16]}... (tool {d.get('tool_version')}): "
              f"desired {d.get('desired_poles')}, gamma {d.get('gamma')}, radius "
              f"{d.get('radius')}, airframe {d.get('airframe')}")
    else:
        print("no design recorded")
    f = log.metadata.get("mavquad.flight")
    if f:
        print("flight: " + ", ".join(f"{k} {v}" for k, v in f.items()))
    notes = [(t, name, text) for t, _pub, name, text in log.events
             if name in ("link", "watchdog") or "failsafe" in text or "setpoints back" in text
             or "disarmed" in text]
    for t, name, text in notes:  # what the link did to the flight
        print(f"  {(t - log.events[0][0]) / 1e9:8.2f} s  {name}: {text}")
    if facts is not None:
        from ..logs.convert import format_facts

        print(format_facts(facts, log))
    return EXIT_OK



def _log_import(args: argparse.Namespace) -> int:
    from ..api.logs import import_log
    from ..check.poles import LogError

    design = api.load_design(args.design) if args.design else None
    try:
        rep = import_log(args.file, args.output, design=design, airframe=args.airframe)
    except LogError as exc:
        print(f"sitl-bridge log import: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    extra = "" if rep.channels < 0 else (f" ({rep.channels} channels, {rep.state_samples} "
                                         f"states, {rep.torque_samples} controller outputs)")
    print(f"{rep.messages} messages imported to {args.output}{extra}")
    for note in rep.notes:
        print(f"note: {note}")
    return EXIT_OK


def add_parsers(sub: Any) -> None:
    """The parsers of ``check-log`` and ``log info|import``."""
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
    ll = lsub.add_parser("loop", help="check each element of the stack's attitude loop "
                         "(filters, rate PID, angle P, loop order) against its own log")
    ll.add_argument("file", help="a PX4 ULog with the high-rate topics or an ArduPilot "
                    "DataFlash log with ATTITUDE_FAST and PID")
    ll.add_argument("--json", action="store_true")
    ll.set_defaults(func=_cmd_log, log_func=_log_loop)
    lim = lsub.add_parser("import", help="convert a PX4 .ulg, ArduPilot .bin or MAVLink "
                          ".tlog to MCAP (format by content)")
    lim.add_argument("file")
    lim.add_argument("-o", "--output", required=True)
    lim.add_argument("--design", help="attach this design to the log")
    lim.add_argument("--airframe", help="airframe TOML: controller output in N m too")
    lim.set_defaults(func=_cmd_log, log_func=_log_import)
