"""How far the surviving optimiser-tuning mutants of ``mavquad/axisfit.py`` move a fit.

``python tools/axisfit_tuning.py`` applies each tuning mutation that ``make mutate
MODULE=mavquad/axisfit.py`` leaves alive (the same text substitution mutmut made: the
weights doubled, the covariance step's floor 2, the g_angle scale's floor 1.001, ftol and
gtol off or at scipy's defaults) to a copy of the module,
fits the flights of ``tests/test_mutants_axisfit.py`` (noise-free, 1e-9 and realistic noise,
known-input and state-feedback, 250 Hz and 50 Hz, far and slow starts) with the original and
the mutant, and prints per mutant the largest change over the flights: of any fitted value
(relative to max(|value|, 1e-3)), in units of the original's sigma, of any sigma (relative),
of the reported noise (relative) and of the evaluation count, and whether ``converged``
changed. docs/lab/2026-12-mutation-testing.md quotes its output. Not part of ``make test``.
"""

from __future__ import annotations

import sys
import types
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import expm

import mavquad.axisfit as original

SOURCE = Path(original.__file__).read_text("utf-8")

#: name -> (original text, mutated text), each original text occurring once in the module.
MUTANTS: dict[str, tuple[str, str]] = {
    "starting weights 2.0 / lvl": ("    prob.w = 1.0 / lvl\n    lo, hi",
                                   "    prob.w = 2.0 / lvl\n    lo, hi"),
    "second pass's weights 2.0 / lvl": ("        prob.w = 1.0 / lvl\n        nl, k",
                                        "        prob.w = 2.0 / lvl\n        nl, k"),
    "covariance step max(2, |x|)": ("h = 1e-5 * max(1.0, abs(nl[i]))",
                                    "h = 1e-5 * max(2.0, abs(nl[i]))"),
    "g_angle scale floor 1.001": ("max(abs(gains0[0]), 1e-3)", "max(abs(gains0[0]), 1.001)"),
    "ftol=None": ("ftol=1e-10,", "ftol=None,"),
    "ftol scipy's default 1e-8": ("ftol=1e-10, ", ""),
    "gtol=None": ("gtol=1e-8,", "gtol=None,"),
}


def _mutant(name: str, old: str, new: str) -> Any:
    if SOURCE.count(old) != 1:
        raise SystemExit(f"error: {name}: the original text is not found once in axisfit.py")
    mod = types.ModuleType(f"mavquad._axisfit_mutant_{abs(hash(name))}")
    mod.__package__ = "mavquad"
    sys.modules[mod.__name__] = mod
    exec(compile(SOURCE.replace(old, new), mod.__name__, "exec"), mod.__dict__)  # noqa: S102
    return mod


def _zoh(tau_s: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([[0, 1, 0], [0, 0, 1], [0, 0, -1 / tau_s]], dtype=float)
    b = np.array([[0, 0, 1], [0, 1, 0], [1 / tau_s, 0, 0]], dtype=float)
    aug = np.zeros((6, 6))
    aug[:3, :3], aug[:3, 3:] = a * dt_s, b * dt_s
    e = expm(aug)
    return e[:3, :3], e[:3, 3:]


def _known_input(u: np.ndarray) -> np.ndarray:
    phi, gam = _zoh(0.025, 0.004)
    x, out = np.array([0.1, -0.2, 0.3]), np.empty((u.size, 2))
    for k in range(u.size):
        out[k] = x[:2]
        x = phi @ x + gam @ np.array([2894.6 * u[k], 0.05, 0.0])
    return out


def _loop(tau: float, ga: float, gr: float, n: int, dt: float) -> np.ndarray:
    phi, gam = _zoh(tau, dt)
    acl = phi - gam[:, :1] @ np.array([[ga, gr, 0.0]])
    x, out = np.array([0.3, 0.2, 0.0]), np.empty((n, 2))
    for k in range(n):
        out[k] = x[:2]
        x = acl @ x + gam[:, 1] * 0.02
    return out


def flights() -> dict[str, dict[str, Any]]:
    """The fits compared: keyword arguments of ``fit_axis`` by name."""
    rng = np.random.default_rng(11)
    u = np.repeat(rng.choice([-1.0, 1.0], 300), 4) * 1e-4
    y = _known_input(u)
    out: dict[str, dict[str, Any]] = {}
    for label, noise in (("exact", (0.0, 0.0)), ("1e-9", (1e-9, 1e-9)), ("noisy", (1e-4, 2e-3))):
        yy = y + rng.standard_normal(y.shape) * noise
        out[f"known input, {label}"] = dict(angle_rad=yy[:, 0], rate_rad_s=yy[:, 1], dt_s=0.004,
                                            mode="known_input", command=u)
    loops = {"PX4-like, exact": (0.03, 120, 18, (100, 15), 500, 0.004, 0.0),
             "PX4-like, 1e-9": (0.03, 120, 18, (100, 15), 500, 0.004, 1e-9),
             "PX4-like, noisy": (0.03, 120, 18, (100, 15), 500, 0.004, 1.0),
             "stiff 400/40, 1e-9": (0.02, 400, 40, (340, 34), 500, 0.004, 1e-9),
             "racing 2000/90, noisy": (0.015, 2000, 90, (1800, 99), 500, 0.004, 1.0),
             "50 Hz, exact": (0.03, 120, 18, (100, 15), 100, 0.02, 0.0),
             "start 4x too low, 1e-9": (0.03, 120, 18, (30, 5), 500, 0.004, 1e-9),
             "small gains 8/4 from 0.5/0.3, 1e-9": (0.02, 8, 4, (0.5, 0.3), 600, 0.004, 1e-9),
             "slow lag 0.2 s, gains 1.5, noisy": (0.2, 1.5, 1.5, (1.4, 1.6), 500, 0.004, 1.0)}
    for label, (tau, ga, gr, g0, n, dt, level) in loops.items():
        y = _loop(tau, ga, gr, n, dt)
        scale = np.array([1e-4, 2e-3]) if level == 1.0 else np.array([level, level])
        y = y + np.random.default_rng(3).standard_normal(y.shape) * scale
        out[label] = dict(angle_rad=y[:, 0], rate_rad_s=y[:, 1], dt_s=dt, gains0=g0,
                          tau0_s=tau if tau > 0.1 else 0.02)
    return out


def _noter(worst: dict[str, tuple[float, str]]) -> Callable[[str, float, str], None]:
    def note(key: str, value: float, case: str) -> None:
        if value > worst.get(key, (0.0, "-"))[0]:
            worst[key] = (value, case)
    return note


def _shower(worst: dict[str, tuple[float, str]]) -> Callable[[str], str]:
    def show(key: str) -> str:
        v, c = worst.get(key, (0.0, "-"))
        return f"{v:.1e} ({c})" if key != "nfev" else f"{int(v)} ({c})"
    return show


def main() -> int:
    warnings.filterwarnings("ignore")
    cases = flights()
    base = {c: original.fit_axis(**kw) for c, kw in cases.items()}
    for name, (old, new) in MUTANTS.items():
        mod = _mutant(name, old, new)
        worst: dict[str, tuple[float, str]] = {}
        conv = []
        note = _noter(worst)
        for c, kw in cases.items():
            f, b = mod.fit_axis(**kw), base[c]
            if "noisy" in c:  # sigma means something only where there is noise
                sd = np.sqrt(np.diag(b.cov))
                note("sigma", float(np.max(np.abs(f.values - b.values) / sd)), c)
                note("std", float(np.max(np.abs(np.sqrt(np.diag(f.cov)) / sd - 1))), c)
                note("noise", float(np.max(np.abs(np.array(f.noise) / b.noise - 1))), c)
            else:
                note("clean", float(np.max(np.abs(f.values - b.values)
                                           / np.maximum(np.abs(b.values), 1e-3))), c)
            note("nfev", abs(f.nfev - b.nfev), c)
            if f.converged != b.converged:
                conv.append(c)

        show = _shower(worst)
        sys.stdout.write(
            f"{name}:\n  noise-free and 1e-9 flights, largest relative change of a value "
            f"{show('clean')}\n  noisy flights: of a value in its sigma {show('sigma')}, "
            f"of a sigma {show('std')}, of the noise level {show('noise')}\n  evaluations "
            f"+-{show('nfev')}; converged changed: {', '.join(conv) or 'never'}\n")
    paths()
    return 0


#: Killed only through the search's path, by the oscillation test: shown here for what they do.
PATH_MUTANTS: dict[str, tuple[str, str]] = {
    "g_angle scaled by g_rate's start": ("scale = np.array([1.0, max(abs(gains0[0]), 1e-3)",
                                         "scale = np.array([1.0, max(abs(gains0[1]), 1e-3)"),
    "g_rate scale floor 1.001": ("max(abs(gains0[1]), 1e-3)", "max(abs(gains0[1]), 1.001)"),
    "gtol=1.00000001": ("gtol=1e-8,", "gtol=1.00000001,"),
}


def paths() -> None:
    """The oscillation of ``test_the_default_evaluation_budget_is_100_per_pass`` under the
    original and the mutants killed through the path; the 50 Hz flight's first pass, where
    it ends, for the original and the doubled starting weights."""
    t = np.arange(100) * 0.004
    y = np.column_stack([np.sin(20.0 * t), 20.0 * np.cos(20.0 * t)]) * 0.1
    y = y + 1e-9 * np.random.default_rng(2).standard_normal(y.shape)
    mods = {"original": original, **{k: _mutant(k, *v) for k, v in PATH_MUTANTS.items()}}
    for name, mod in mods.items():
        f = mod.fit_axis(y[:, 0], y[:, 1], 0.004, gains0=(400.0, 0.1))
        lag_ms, g_rate = f.value("tau_s") * 1e3, f.value("g_rate")
        sys.stdout.write(f"oscillation, {name}: {f.nfev} evaluations, converged {f.converged}, "
                         f"lag {lag_ms:.1f} ms, g_rate {g_rate:.2f} 1/s, "
                         f"noise {f.noise[0]:.1e} rad, {f.noise[1]:.1e} rad/s\n")
    runs_out = 0
    for w in (19.5, 20.0, 20.5):  # the oscillation's variants: frequency, rate gain, start
        tt = np.column_stack([np.sin(w * t), w * np.cos(w * t)]) * 0.1
        tt = tt + 1e-9 * np.random.default_rng(2).standard_normal(tt.shape)
        for g_rate0 in (0.05, 0.1, 0.2):
            for off in (0.97, 1.0, 1.03):
                f = original.fit_axis(tt[:, 0], tt[:, 1], 0.004, gains0=(400.0 * off, g_rate0))
                runs_out += f.nfev == 200 and not f.converged
    sys.stdout.write(f"oscillation variants (19.5/20/20.5 rad/s, g_rate 0.05/0.1/0.2, start "
                     f"x 0.97/1/1.03): {runs_out} of 27 use up 100 + 100, not converged\n")
    kw = flights()["50 Hz, exact"]
    pair: dict[str, Any] = {"original": original, "starting weights 2.0 / lvl":
                            _mutant("w2", *MUTANTS["starting weights 2.0 / lvl"])}
    for name, mod in pair.items():
        ends: list[tuple[int, int, float]] = []
        solver = mod.least_squares

        def spy(*a: Any, _s: Any = solver, _e: Any = ends, **k: Any) -> Any:
            r = _s(*a, **k)
            _e.append((int(r.nfev), int(r.status), float(r.optimality)))
            return r

        mod.least_squares = spy
        mod.fit_axis(**kw)
        mod.least_squares = solver
        sys.stdout.write(f"50 Hz, {name}: first pass {ends[0][0]} evaluations, scipy status "
                         f"{ends[0][1]}, gradient {ends[0][2]:.1e}\n")


if __name__ == "__main__":
    raise SystemExit(main())
