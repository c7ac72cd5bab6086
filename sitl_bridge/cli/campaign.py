"""``sitl-bridge campaign``: many lockstep flights over an uncertainty set."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

from ..api import core as api
from ..errors import LinkError
from .common import (
    EXIT_OK,
    _parse_init,
    _raise_interrupt,
)

__all__ = ["add_parsers"]


def _cmd_campaign(args: argparse.Namespace) -> int:
    from ..api.logs import campaign_client, campaign_table
    from ..campaign.plan import CampaignConfig
    from ..campaign.run import prepare, run_campaign
    from ..procs import stop_all

    design_path = Path(args.design)
    api.load_design(args.design)  # one clear line for a bad design, before any cluster starts
    if args.workers is not None and args.workers < 1:
        raise LinkError(f"--workers {args.workers} must be at least 1")
    cfg = CampaignConfig(args.flights, args.vary, args.seed, args.sampler, args.duration,
                         _parse_init(args.init), args.timeout, warm=not args.cold)
    out = Path(args.out)
    prepare(cfg, design_path, out)  # a DIR of another campaign is refused before any cluster
    with campaign_client(args.scheduler, args.workers, warm=cfg.warm,
                         connect_timeout_s=args.connect_timeout) as (client, where):
        print(f"sitl-bridge campaign: {args.flights} flights on {where}; results in {out}",
              file=sys.stderr, flush=True)
        signal.signal(signal.SIGTERM, _raise_interrupt)
        try:
            tty = sys.stderr.isatty()  # a terminal gets one line redrawn, a log one per flight
            design, dims, rows = run_campaign(
                client, cfg, design_path, out, pin=not args.no_pin,
                progress=lambda line: print(f"\r  {line}" if tty else f"  {line}",
                                            end="" if tty else "\n", file=sys.stderr,
                                            flush=True))
        except KeyboardInterrupt:
            stop_all(refuse_new=True)
            print(f"\nsitl-bridge campaign: interrupted; the flights done are kept in {out}: "
                  "the same command resumes", file=sys.stderr)
            raise
        print(file=sys.stderr)
    s = campaign_table(out, cfg, design, dims, rows).summary
    print(f"{s['checked']} of {s['flights']} flights checked: PASS {s['passed']}, FAIL "
          f"{s['failed']}, crashed {s['crashed']}, timed out {s['timeout']}; theory and flight "
          f"agree on {s['theory']['agree']}")
    print(f"report: {out / 'report.md'}, {out / 'results.csv'}, {out / 'poles.png'}")
    return EXIT_OK


def add_parsers(sub: Any) -> None:
    """Add the parser of ``campaign`` to the ``sitl-bridge`` subcommands."""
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
