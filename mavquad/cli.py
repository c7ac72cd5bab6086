"""The ``mavquad`` command: design, audit, spread, plots. Parsing and printing only.

Exit codes: 0 success; 2 bad input or an infeasible design (the message names the
culprit); 1 an environment failure (a file that cannot be written).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .airframe import Airframe, load_airframe
from .errors import DesignInputError, MavquadError
from .model import UncertaintyModel, UncertaintySet
from .version import __version__

EXIT_OK = 0
EXIT_RUNTIME = 1
EXIT_INPUT = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> Any:  # one line, no usage dump
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see --help)\n")


def _parse_complex(text: str) -> complex:
    t = text.strip().replace(" ", "").replace("i", "j")
    if not t:
        raise DesignInputError("empty desired pole")
    try:
        return complex(t)
    except ValueError:
        raise DesignInputError(f"desired pole {text!r} is not a number like -2+2i") from None


def parse_desired(text: str) -> tuple[complex, ...]:
    """``"-2+2i,-2-2i,-3"`` -> poles."""
    return tuple(_parse_complex(p) for p in text.split(","))


def parse_fix(text: str) -> dict[str, float]:
    """``"k1=0.005,k2=0.003"`` -> gains."""
    out: dict[str, float] = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep:
            raise DesignInputError(f"--fix entry {item!r} is not NAME=VALUE")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise DesignInputError(f"--fix value for {name.strip()!r} is not a number: "
                                   f"{value!r}") from None
    return out


def _write_atomic(path: Path, text: str) -> None:
    """Write a file completely or not at all."""
    from .api import write_atomic

    write_atomic(path, text)


def _progress(msg: str) -> None:
    print(f"  {msg}", file=sys.stderr, flush=True)


def _airframe(path: str | None) -> Airframe:
    return Airframe.paper() if path is None else load_airframe(path)


def _cmd_design(args: argparse.Namespace) -> int:
    from .design import default_spec, design_to_dict, run_design
    from .retention import DEFAULT_DESIRED
    from .stacks import stack_limits
    from .stockloop import STOCK_SETTINGS, stack_loop

    af = _airframe(args.airframe)
    desired = parse_desired(args.desired) if args.desired else DEFAULT_DESIRED
    q = float(args.q_bound)
    if not (np.isfinite(q) and q >= 0):
        raise DesignInputError(f"--q-bound must be finite and >= 0, got {args.q_bound}")
    model: UncertaintyModel = args.uncertainty or ("gyro" if args.plant == "flown" else "paper")
    spec = default_spec(af, plant=args.plant, lag_s=args.lag_s, rate_hz=args.rate_hz,
                        delay_periods=args.delay_periods,
                        inertia_rel=None if args.inertia_pct is None else args.inertia_pct / 100,
                        arm_rel=args.arm_pct / 100, lag_range_s=_lag_range(args.lag_range),
                        desired=desired, gamma=float(args.gamma), radius=float(args.radius),
                        fixed=parse_fix(args.fix),
                        uncertainty=UncertaintySet(model, ((-q, q), (-q, q))),
                        limits=None if args.stack is None else stack_limits(args.stack),
                        stack_loop=_stack_loop(args, STOCK_SETTINGS, stack_loop))
    t0 = time.perf_counter()
    print(f"mavquad design: {af.name}, desired {args.desired or '-2+2i,-2-2i,-3'}, gamma "
          f"{spec.gamma:g}, radius {spec.radius:g}, uncertainty {model} "
          f"|q| <= {q:g}, plant {args.plant}", file=sys.stderr)
    res = run_design(spec, samples=args.samples, seed=args.seed, progress=_progress)
    doc = design_to_dict(res)
    _write_atomic(Path(args.output), json.dumps(doc, indent=2) + "\n")
    print(f"design written to {args.output} in {time.perf_counter() - t0:.1f} s")
    return _print_design(doc)


def _stack_loop(args: argparse.Namespace, stock: dict[str, Any], make: Any) -> Any:
    """The stack loop ``--stack`` / ``--loop`` / ``--loop-setting`` ask for, or None."""
    settings: dict[str, float] = {}
    for item in args.loop_setting:
        name, sep, value = item.partition("=")
        try:
            settings[name.strip()] = float(value) if sep else float("nan")
        except ValueError:
            settings[name.strip()] = float("nan")
        if not np.isfinite(settings[name.strip()]):
            raise DesignInputError(f"--loop-setting {item!r} is not NAME=NUMBER")
    loop = args.loop or ("stock" if args.stack in stock else "lumped")
    if loop == "lumped":
        if settings or args.filter_tolerance:
            raise DesignInputError("--loop-setting and --filter-tolerance need a stack loop: "
                                   "give --stack px4 (and not --loop lumped)")
        return None
    if args.stack is None:
        raise DesignInputError("--loop stock needs --stack (which stack's loop)")
    if args.stack not in stock:
        raise DesignInputError(f"no loop model for {args.stack} yet: give --loop lumped "
                               "(the lumped lag, with the stack's ranges)")
    unknown = sorted(set(settings) - set(stock[args.stack]))
    if unknown:
        raise DesignInputError(f"--loop-setting {unknown[0]} is not a {args.stack} loop "
                               f"setting; one of {', '.join(sorted(stock[args.stack]))}")
    tol = float(args.filter_tolerance)
    if not (np.isfinite(tol) and 0 <= tol < 100):
        raise DesignInputError(f"--filter-tolerance must be a percentage in [0, 100), got "
                               f"{args.filter_tolerance}")
    return make(args.stack, {**stock[args.stack], **settings}, cutoff_tolerance_rel=tol / 100)


def _print_design(doc: dict[str, Any]) -> int:
    """Print a design document's gains, box, poles, certificate and sampled check; the exit
    code: 0 when the certificate passed and the sampled check found no violation, else 1."""
    print(f"{'gain':<5}{'nominal':>14}{'box lo':>14}{'box hi':>14}{'half-width':>12}")
    for n, g in doc["gains"].items():
        lo, hi = doc["box"][n]
        # relative to the nominal gain: undefined for a nominal of 0
        rel = f"{(hi - lo) / (2 * abs(g)):>11.2%}" if g else f"{'n/a':>11}"
        tag = " (fixed)" if n in doc["fixed"] else ""
        print(f"{n:<5}{g:>14.6g}{lo:>14.6g}{hi:>14.6g}{rel}{tag}")
    print("poles: " + ", ".join(f"{p[0]:.4f}{p[1]:+.4f}i" for p in doc["poles"]))
    cert = doc["certificate"]
    sampled = cert["sampled"]
    print(f"certificate: {'PASSED' if cert['passed'] else 'FAILED ' + cert['reason']} "
          f"({cert['segments']} boundary segments, {cert['vertices']} vertices)")
    if cert["passed"]:
        print(f"certified: {doc['certified']}")
    else:
        print(f"not certified: the certificate failed, so the box is not guaranteed to keep "
              f"{doc['certified']}")
    print(f"sampled check: {sampled['vertices']} vertices + {sampled['random']} random members: "
          f"worst retained shift {sampled['worst_retained_shift']:.4f} (radius {doc['radius']:g}), "
          f"worst residue real part {sampled['worst_residue_real']:.4f} (gamma {doc['gamma']:g}), "
          f"violations {sampled['violations']}")
    return EXIT_OK if cert["passed"] and sampled["violations"] == 0 else EXIT_RUNTIME


def _lag_range(text: str | None) -> tuple[float, float] | None:
    """``"0.018:0.022"`` -> (lo, hi) in s."""
    if text is None:
        return None
    lo, sep, hi = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return (float(lo), float(hi))
    except ValueError:
        raise DesignInputError(f"--lag-range {text!r} is not LO:HI in seconds, e.g. "
                               "0.018:0.022") from None


def _cmd_audit(args: argparse.Namespace) -> int:
    from .audit import run_audit

    claims = run_audit(_airframe(args.airframe))
    doc = {"tool_version": __version__, "claims": [c.to_dict() for c in claims]}
    text = json.dumps(doc, indent=2) + "\n"
    if args.output:
        _write_atomic(Path(args.output), text)
    if args.json and not args.output:
        sys.stdout.write(text)
        return EXIT_OK
    print(f"{'claim':<26}{'where':<26}{'holds':<7}detail")
    for c in claims:
        print(f"{c.id:<26}{c.where:<26}{'yes' if c.holds else 'NO':<7}{c.detail}")
    if args.output:
        print(f"audit written to {args.output}")
    return EXIT_OK


def _load(path: str) -> Any:
    from .api import load_design

    return load_design(path)


def _cmd_spread(args: argparse.Namespace) -> int:
    from .design import sampled_check

    design = _load(args.design)
    spec = design.spec()
    t0 = time.perf_counter()
    chk = sampled_check(spec, design.box, samples=args.samples, seed=args.seed)
    dt = time.perf_counter() - t0
    out = {"members": chk.vertices + chk.random, "worst_retained_shift": chk.worst_retained_shift,
           "worst_residue_real": chk.worst_residue_real, "violations": chk.violations,
           "radius": spec.radius, "gamma": spec.gamma, "seconds": dt}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"spread over box x q-set ({spec.uncertainty.model}): {out['members']} members in "
              f"{dt:.2f} s; worst retained shift {chk.worst_retained_shift:.4f} "
              f"(radius {spec.radius:g}); worst residue real part {chk.worst_residue_real:.4f} "
              f"(gamma {spec.gamma:g}); violations {chk.violations}")
    return EXIT_OK if chk.violations == 0 else EXIT_RUNTIME


def _cmd_plots(args: argparse.Namespace) -> int:
    design = _load(args.design)  # first: a bad file is told before 1.5 s of plotting imports
    from .plots import write_figures

    for path in write_figures(design, args.out):
        print(f"wrote {path}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``mavquad``."""
    p = _Parser(prog="mavquad", description="Robust quadrotor attitude design by pole retention")
    p.add_argument("--version", action="version", version=f"mavquad {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    d = sub.add_parser("design", help="design a certified robust box of gains")
    d.add_argument("--airframe", help="airframe TOML (default: Table I of the paper)")
    d.add_argument("--desired", help="poles to retain, e.g. -2+2i,-2-2i,-3 (rad/s)")
    d.add_argument("--gamma", type=float, default=-3.0, help="gamma line sigma (rad/s)")
    d.add_argument("--radius", type=float, default=0.1, help="retention radius rho (rad/s)")
    d.add_argument("--fix", default="", help="fixed gains, e.g. k1=0.005,k2=0.003")
    d.add_argument("--uncertainty", choices=("paper", "gyro"), default=None,
                   help="where q enters A(q): as printed in (24), or the gyroscopic coupling "
                        "(default: gyro on the flown plant, paper on the ideal one)")
    d.add_argument("--plant", choices=("flown", "ideal"), default="flown",
                   help="design for the plant that flies (actuator lag, sampled control, "
                        "delay; default) or the paper's (7)-(8)")
    d.add_argument("--lag-s", type=float, default=None,
                   help="actuator lag (s; default the airframe's actuator_tau_s)")
    d.add_argument("--rate-hz", type=float, default=250.0,
                   help="control rate with zero-order hold (Hz; 0 = continuous)")
    d.add_argument("--delay-periods", type=int, default=0,
                   help="transport delay in control periods (0 in lockstep)")
    d.add_argument("--inertia-pct", type=float, default=None,
                   help="each inertia within +- this %% (default 1)")
    d.add_argument("--arm-pct", type=float, default=0.0, help="arm length within +- this %%")
    d.add_argument("--stack", choices=("px4", "ardupilot"), default=None,
                   help="keep the gains within this stack's documented angle-P and rate-P "
                        "ranges (or say which desired pole cannot be represented)")
    d.add_argument("--loop", choices=("stock", "lumped"), default=None,
                   help="with --stack: design for the loop the stack runs with its stock "
                        "filters (stock; the default for px4) or for the lumped lag alone "
                        "(lumped; the default for ardupilot, whose loop is not modelled yet)")
    d.add_argument("--loop-setting", action="append", default=[], metavar="NAME=VALUE",
                   help="a loop setting other than the stack's stock value (e.g. "
                        "MC_YAW_TQ_CUTOFF=0); the export then carries it")
    d.add_argument("--filter-tolerance", type=float, default=0.0, metavar="PCT",
                   help="with a stack loop: each filter cutoff within +- this %% of its "
                        "setting (certified at both ends, judged between; default 0)")
    d.add_argument("--lag-range", default=None,
                   help="actuator lag range LO:HI in s (default the lag +- 0.002)")
    d.add_argument("--q-bound", type=float, default=0.6, help="|q_i| bound (1/s), (25)")
    d.add_argument("--samples", type=int, default=100_000,
                   help="random members in the sampled check (>= 1e5 recommended)")
    d.add_argument("--seed", type=int, default=0, help="seed of the sampled check")
    d.add_argument("-o", "--output", default="design.json", help="design document to write")
    d.set_defaults(func=_cmd_design)

    a = sub.add_parser("audit", help="recompute every numerical claim of the paper")
    a.add_argument("--airframe", help="airframe TOML (default: Table I)")
    a.add_argument("--json", action="store_true", help="print JSON instead of the table")
    a.add_argument("-o", "--output", help="also write the JSON to this file")
    a.set_defaults(func=_cmd_audit)

    s = sub.add_parser("spread", help="pole spread of a design over its box x q-set")
    s.add_argument("--design", required=True)
    s.add_argument("--samples", type=int, default=100_000)
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=_cmd_spread)

    f = sub.add_parser("plots", help="write Figs. 3-7 style PNGs for a design")
    f.add_argument("--design", required=True)
    f.add_argument("--out", default="out")
    f.set_defaults(func=_cmd_plots)
    return p


def _merge_option_values(argv: Sequence[str]) -> list[str]:
    """Let ``--desired -2+2i,...`` through argparse (a value that starts with '-')."""
    out: list[str] = []
    it = iter(range(len(argv)))
    skip = False
    for i in it:
        if skip:
            skip = False
            continue
        if argv[i] == "--desired" and i + 1 < len(argv):
            out.append(f"--desired={argv[i + 1]}")
            skip = True
        else:
            out.append(argv[i])
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mavquad``; returns the exit code."""
    args = build_parser().parse_args(_merge_option_values(sys.argv[1:] if argv is None else argv))
    try:
        return int(args.func(args))
    except MavquadError as exc:
        print(f"mavquad {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except BrokenPipeError:  # the reader went away (`| head`): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""  # a full disk names no file
        print(f"mavquad {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_RUNTIME
    except KeyboardInterrupt:
        print(f"mavquad {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
