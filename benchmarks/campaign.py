"""Campaign throughput: flights per minute with 1 and 2 Dask workers, and Dask's own cost.

Usage: ``.venv/bin/python benchmarks/campaign.py [--flights 12] [--design out/design.json]``

Flies the same seeded flights three times, each into a fresh directory:

* **plain loop**: :func:`sitl_bridge.campaign.run_campaign` with no client, one flight after
  the other in this process (the named baseline);
* **Dask, 1 worker** and **Dask, 2 workers**: a ``LocalCluster`` (single-threaded workers,
  flights pinned to the worker's CPU), as ``sitl-bridge campaign`` runs it.

Prints flights per minute, the speed-up and scaling efficiency of 2 workers over 1, and the
per-flight overhead Dask adds over the plain loop (both one flight at a time). Only the
flying is timed (cluster start-up and the report are printed separately).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from sitl_bridge.campaign import CampaignConfig, run_campaign


def _design(path: str | None, tmp: Path) -> Path:
    if path:
        return Path(path)
    from mavquad.airframe import Airframe
    from mavquad.design import design_to_dict, run_design
    from mavquad.retention import DesignSpec

    out = tmp / "design.json"
    out.write_text(json.dumps(design_to_dict(run_design(DesignSpec(Airframe.paper())))))
    return out


def _fly(client: object, cfg: CampaignConfig, design: Path, out: Path) -> tuple[float, int]:
    t0 = time.perf_counter()
    _d, _dims, rows = run_campaign(client, cfg, design, out)
    wall = time.perf_counter() - t0
    return wall, sum(r.get("status") == "ok" for r in rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=12)
    ap.add_argument("--design", help="design.json (default: the default design, made here)")
    ap.add_argument("--vary", default="ixx=10%,iyy=10%,izz=10%")
    args = ap.parse_args()
    from dask.distributed import Client, LocalCluster

    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        design = _design(args.design, tmp)
        cfg = CampaignConfig(args.flights, args.vary, seed=1)
        results: dict[str, tuple[float, int]] = {}
        results["plain loop"] = _fly(None, cfg, design, tmp / "plain")
        for workers in (1, 2):
            t0 = time.perf_counter()
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=False,
                                   dashboard_address=None)
            client = Client(cluster)
            start_s = time.perf_counter() - t0
            try:
                results[f"Dask, {workers} worker{'s' if workers > 1 else ''}"] = _fly(
                    client, cfg, design, tmp / f"dask{workers}")
            finally:
                client.close()
                cluster.close()
            sys.stdout.write(f"LocalCluster({workers}) start-up: {start_s:.2f} s (not timed "
                             "below)\n")
    n = args.flights
    sys.stdout.write(f"\n{n} lockstep flights of {cfg.duration_s:g} s simulated each, "
                     f"--vary {args.vary}\n")
    sys.stdout.write(f"{'run':<18}{'wall (s)':>10}{'flights/min':>13}{'s/flight':>10}"
                     f"{'checked':>9}\n")
    for name, (wall, ok) in results.items():
        sys.stdout.write(f"{name:<18}{wall:>10.2f}{60 * n / wall:>13.1f}{wall / n:>10.2f}"
                         f"{ok:>9}\n")
    w1, w2, plain = (results["Dask, 1 worker"][0], results["Dask, 2 workers"][0],
                     results["plain loop"][0])
    speedup = w1 / w2
    sys.stdout.write(f"\n2 workers vs 1: {speedup:.2f}x, scaling efficiency "
                     f"{100 * speedup / 2:.0f} %\n")
    sys.stdout.write(f"Dask, 1 worker vs plain loop: {w1 / plain:.3f}x, overhead "
                     f"{1000 * (w1 - plain) / n:+.0f} ms per flight\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
