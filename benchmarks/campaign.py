"""Campaign throughput: flights per minute, cold and warm workers side by side.

Usage: ``.venv/bin/python benchmarks/campaign.py [--flights 48] [--design out/design.json]``

48 flights by default: a campaign long enough that starting the workers and checking the
last flight alone are not most of it (12 warm flights on 2 cores take about 7 s, of which
about 2 s are the start-up and the last check). Each run also prints the seconds until its
first result and the flights a minute after it, so any campaign's length can be judged.

Flies the same seeded flights (10 s, recorded, pole-checked) four times, each into a fresh
directory:

* **plain loop, cold** and **plain loop, warm**: :func:`sitl_bridge.campaign.run.run_campaign`
  with no client, in this process: cold starts a vehicle, a streamer and a recorder per
  flight (the named baseline), warm keeps one vehicle and streamer and one recording child
  (:mod:`sitl_bridge.campaign.warm`);
* **Dask, 2 workers, cold** and **warm**: a ``LocalCluster`` as ``sitl-bridge campaign``
  makes one (flights pinned to the worker's CPU; warm workers run 2 tasks, so a flight's
  check overlaps the next flight).

Prints flights per minute, warm over cold, 2 workers over 1, and the load average (the
machine is shared: compare within one run). Only the flying is timed (cluster start-up and
the report are printed separately); a warm run's time includes starting its workers.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

from sitl_bridge.campaign.plan import CampaignConfig
from sitl_bridge.campaign.run import run_campaign


def _design(path: str | None, tmp: Path) -> Path:
    if path:
        return Path(path)
    from mavquad.airframe import Airframe
    from mavquad.design import design_to_dict, run_design
    from mavquad.retention import DesignSpec

    out = tmp / "design.json"
    out.write_text(json.dumps(design_to_dict(run_design(DesignSpec(Airframe.paper())))))
    return out


def _cpu_s() -> float:
    """CPU seconds of this process (Dask's threads included) and its reaped children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _fly(client: object, cfg: CampaignConfig, design: Path, out: Path
         ) -> tuple[float, int, float, float, float]:
    """Wall s, flights checked, CPU s of the campaign (every process it started), and from
    the times its result rows were written: s until the first, flights a minute after it."""
    t0, c0, t0_ns = time.perf_counter(), _cpu_s(), time.time_ns()
    _d, _dims, rows = run_campaign(client, cfg, design, out)
    wall = time.perf_counter() - t0
    done_s = sorted((p.stat().st_mtime_ns - t0_ns) / 1e9
                    for p in (out / "flights").glob("flight_????.json"))
    after = (60 * (len(done_s) - 1) / (done_s[-1] - done_s[0])
             if len(done_s) > 1 and done_s[-1] > done_s[0] else float("nan"))
    return (wall, sum(r.get("status") == "ok" for r in rows), _cpu_s() - c0,
            done_s[0] if done_s else float("nan"), after)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=48)
    ap.add_argument("--design", help="design.json (default: the default design, made here)")
    ap.add_argument("--vary", default="ixx=10%,iyy=10%,izz=10%")
    args = ap.parse_args()
    from dask.distributed import Client, LocalCluster

    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        design = _design(args.design, tmp)
        results: dict[str, tuple[float, int, float, float, float]] = {}
        for warm in (False, True):
            cfg = CampaignConfig(args.flights, args.vary, seed=1, warm=warm)
            kind = "warm" if warm else "cold"
            results[f"plain loop, {kind}"] = _fly(None, cfg, design, tmp / f"plain_{kind}")
        for warm in (False, True):
            cfg = CampaignConfig(args.flights, args.vary, seed=1, warm=warm)
            kind = "warm" if warm else "cold"
            t0 = time.perf_counter()
            cluster = LocalCluster(n_workers=2, threads_per_worker=2 if warm else 1,
                                   processes=False, dashboard_address=None)
            client = Client(cluster)
            start_s = time.perf_counter() - t0
            try:
                results[f"Dask, 2 workers, {kind}"] = _fly(client, cfg, design,
                                                          tmp / f"dask_{kind}")
            finally:
                client.close()
                cluster.close()
            sys.stdout.write(f"LocalCluster(2, {kind}) start-up: {start_s:.2f} s (not timed "
                             "below)\n")
    n = args.flights
    one, five, _ = os.getloadavg()
    sys.stdout.write(f"\n{n} lockstep flights of {cfg.duration_s:g} s simulated each, recorded "
                     f"and checked, --vary {args.vary}; load average {one:.1f} / {five:.1f} "
                     f"(1 / 5 min) on {os.cpu_count()} CPUs\n")
    ncpu = os.cpu_count() or 1
    sys.stdout.write(f"{'run':<24}{'wall (s)':>10}{'flights/min':>13}{'s/flight':>10}"
                     f"{'checked':>9}{'CPU s/flight':>14}{'CPU-bound /min':>16}"
                     f"{'1st row (s)':>13}{'/min after':>12}\n")
    for name, (wall, ok, cpu, first_s, after) in results.items():
        sys.stdout.write(f"{name:<24}{wall:>10.2f}{60 * n / wall:>13.1f}{wall / n:>10.2f}"
                         f"{ok:>9}{cpu / n:>14.2f}{60 * ncpu * n / cpu:>16.0f}"
                         f"{first_s:>13.2f}{after:>12.1f}\n")
    sys.stdout.write(f"(CPU s/flight: user + system time of every process the campaign ran; "
                     f"CPU-bound /min: {ncpu} idle CPUs' worth of flights a minute at that cost; "
                     "1st row: s until the first flight's result was written, start-up "
                     "included; /min after: the flights a minute from then to the last "
                     "result)\n")
    for where in ("plain loop", "Dask, 2 workers"):
        cold, warm = results[f"{where}, cold"][0], results[f"{where}, warm"][0]
        sys.stdout.write(f"{where}: warm vs cold {cold / warm:.2f}x\n")
    for kind in ("cold", "warm"):
        plain, dask2 = results[f"plain loop, {kind}"][0], results[f"Dask, 2 workers, {kind}"][0]
        sys.stdout.write(f"{kind}: 2 workers vs plain loop {plain / dask2:.2f}x\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
