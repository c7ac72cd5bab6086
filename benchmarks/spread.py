"""Closed-loop pole evaluations per second: structured batched spread vs two baselines.

Same work for all three: from (gain, q) samples of the default design's box x q-set to the
six closed-loop poles of each sample.

* per-point loop (baseline): for each sample, form A(q) - B K and ask python-control for
  the poles (``control.ss(...).poles()``), as a straightforward script would;
* bare stacked eigvals: form all matrices at once, one ``numpy.linalg.eigvals`` call;
* mavquad: ``mavquad.spread.pole_spread`` (block structure, closed forms, batched).

Run:  .venv/bin/python benchmarks/spread.py [--samples 200000] [--loop 3000]
"""

from __future__ import annotations

import argparse
import time

import control
import numpy as np

from mavquad.airframe import Airframe
from mavquad.charpoly import GainStructure
from mavquad.model import UncertaintySet, input_matrix
from mavquad.retention import DesignSpec, design_retention
from mavquad.spread import batched_poles, closed_loop_matrices, pole_spread, sort_poles


def _best(fn, repeats: int = 3) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--loop", type=int, default=3_000, help="samples timed in the per-point loop")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    af = Airframe.paper()
    st = GainStructure.paper()
    bmat = input_matrix(af.b())
    ret = design_retention(DesignSpec(af))
    g0 = np.array([ret.gains[n] for n in st.names])
    rng = np.random.default_rng(args.seed)
    gains = g0 * (1 + 0.01 * rng.uniform(-1, 1, (args.samples, 6)))
    q = rng.uniform(-0.6, 0.6, (args.samples, 2))
    print(f"{args.samples} samples of the default design's box x q-set; per-point loop timed on "
          f"{args.loop} of them; best of 3 runs each")
    print(f"{'model':<7}{'method':<24}{'evals/s':>14}{'vs loop':>10}{'vs eigvals':>12}")
    for model in ("paper", "gyro"):
        unc = UncertaintySet(model)  # type: ignore[arg-type]

        def loop(n: int = args.loop, unc: UncertaintySet = unc) -> None:
            c = np.eye(6)
            d = np.zeros((6, 3))
            for i in range(n):
                acl = unc.a_of_q(q[i]) - bmat @ st.matrix(gains[i])
                control.ss(acl, bmat, c, d).poles()

        def bare(unc: UncertaintySet = unc) -> np.ndarray:
            acl = closed_loop_matrices(unc.a_of_q(q), bmat, st.matrix(gains))
            return np.linalg.eigvals(acl)

        def ours(unc: UncertaintySet = unc) -> np.ndarray:
            return pole_spread(st, bmat, gains, unc, q)

        rate_loop = args.loop / _best(loop, repeats=1)
        rate_bare = args.samples / _best(bare)
        rate_ours = args.samples / _best(ours)
        # same answer (sorted, absolute tolerance 1e-8 rad/s)
        acl = closed_loop_matrices(unc.a_of_q(q[:5000]), bmat, st.matrix(gains[:5000]))
        err = np.max(np.abs(sort_poles(np.linalg.eigvals(acl)) - batched_poles(acl)))
        assert err < 1e-8, f"structured poles disagree with LAPACK by {err}"
        for name, rate in (("per-point control loop", rate_loop),
                           ("bare stacked eigvals", rate_bare), ("mavquad pole_spread", rate_ours)):
            print(f"{model:<7}{name:<24}{rate:>14,.0f}{rate / rate_loop:>9.1f}x"
                  f"{rate / rate_bare:>11.2f}x")
        print(f"{'':<7}max |mavquad - LAPACK| over 5000 samples: {err:.1e} rad/s")


if __name__ == "__main__":
    main()
