"""The fleet report of a campaign: numbers from the per-flight rows, then Markdown, CSV, plot.

:func:`summarize` is pure (rows in, numbers out) so the report's every figure can be checked
against the rows; :func:`write_report` writes ``report.md``, ``results.csv`` and ``poles.png``.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mavquad.design import LoadedDesign, design_hash

from .plan import CampaignConfig
from .rows import CSV_FIELDS
from .vary import Dimension

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["summarize", "write_report", "BINS"]

#: Equal-width bins per varied quantity in the report.
BINS = 4


def _bin_of(value: float, dim: Dimension) -> int:
    if dim.hi <= dim.lo:
        return 0
    return min(BINS - 1, max(0, int((value - dim.lo) / (dim.hi - dim.lo) * BINS)))


def _decided(row: dict[str, Any]) -> bool:
    return row.get("verdict") in ("PASS", "FAIL")


def summarize(rows: Sequence[dict[str, Any]], dims: Sequence[Dimension],
              design: LoadedDesign) -> dict[str, Any]:
    """Every number of the report, from the rows.

    Returns a dict with ``flights``, ``checked`` (flown and pole-checked), ``passed``,
    ``failed``, ``crashed``, ``timeout``, ``check_failed``, ``pass_rate`` (of checked),
    ``gamma_violations``, ``radius_violations``, ``bins`` (per dimension: per bin
    ``lo``/``hi``/``flights``/``passed``/``worst_re``/``worst_error``), ``boundary`` (per
    dimension: the range of values among gamma violations, or None), and ``theory``: the
    predicted verdict of each flight's sampled plant against its flown verdict
    (``agree``, ``pred_ok_flew_fail``, ``pred_fail_flew_ok``).
    """
    checked = [r for r in rows if r.get("status") == "ok"]
    out: dict[str, Any] = {
        "flights": len(rows), "checked": len(checked),
        "passed": sum(r["verdict"] == "PASS" for r in checked),
        "failed": sum(r["verdict"] == "FAIL" for r in checked),
        "inconclusive": sum(r["verdict"] == "INCONCLUSIVE" for r in checked),
        "crashed": sum(r.get("status") == "crashed" for r in rows),
        "timeout": sum(r.get("status") == "timeout" for r in rows),
        "check_failed": sum(r.get("status") == "check-failed" for r in rows),
        # among decided flights: an INCONCLUSIVE one shows no violation, only no evidence
        "gamma_violations": sum(_decided(r) and not r["gamma_ok"] for r in checked),
        "radius_violations": sum(_decided(r) and not r["radius_ok"] for r in checked),
    }
    out["pass_rate"] = out["passed"] / len(checked) if checked else math.nan
    bins: dict[str, list[dict[str, Any]]] = {}
    boundary: dict[str, tuple[float, float] | None] = {}
    for d in dims:
        width = (d.hi - d.lo) / BINS
        per = [{"lo": d.lo + i * width, "hi": d.lo + (i + 1) * width, "flights": 0,
                "passed": 0, "worst_re": -math.inf, "worst_error": 0.0} for i in range(BINS)]
        for r in checked:
            b = per[_bin_of(r[f"vary_{d.name}"], d)]
            b["flights"] += 1
            b["passed"] += r["verdict"] == "PASS"
            if not math.isnan(r.get("rightmost_re", math.nan)):
                b["worst_re"] = max(b["worst_re"], r["rightmost_re"])
            if not math.isnan(r.get("max_retained_error", math.nan)):
                b["worst_error"] = max(b["worst_error"], r["max_retained_error"])
        bins[d.name] = per
        bad = [r[f"vary_{d.name}"] for r in checked if _decided(r) and not r["gamma_ok"]]
        boundary[d.name] = (min(bad), max(bad)) if bad else None
    out["bins"] = bins
    out["boundary"] = boundary
    pred_ok = [bool(r.get("pred_ok")) for r in checked]
    flew_ok = [r["verdict"] == "PASS" for r in checked]
    out["theory"] = {
        "pred_ok": sum(pred_ok),
        "pred_match": sum(bool(r.get("pred_match")) for r in checked),
        "agree": sum(p == f for p, f in zip(pred_ok, flew_ok, strict=True)),
        "pred_ok_flew_fail": sum(p and not f for p, f in zip(pred_ok, flew_ok, strict=True)),
        "pred_fail_flew_ok": sum(f and not p for p, f in zip(pred_ok, flew_ok, strict=True)),
    }
    return out


def _nominal_line(design: LoadedDesign) -> str:
    from .plan import predicted_poles

    pred = predicted_poles(design, design.airframe)
    worst = max(min(abs(p - d) for p in pred) for d in design.desired)
    return (f"on the nominal airframe (lag {design.airframe.actuator_tau_s:g} s) the retained "
            f"poles sit up to {worst:.3f} from the desired ones (radius {design.radius:g}).")


def theory_boundary(design: LoadedDesign, dim: Dimension, points: int = 241
                    ) -> tuple[float, float, float | None]:
    """Where, moving ``dim`` alone from the nominal airframe, the predicted residues first
    cross gamma: ``(scan_lo, scan_hi, crossing)`` over three times the sampled range
    (crossing None when none is found; the value nearest the nominal when several are).
    """
    from dataclasses import replace

    from .plan import predicted_poles
    from .vary import NAMES

    field = NAMES[dim.name][0]
    width = dim.hi - dim.lo
    lo, hi = dim.lo - width, dim.hi + width
    if dim.name in ("ixx", "iyy", "izz", "arm", "lag"):
        lo = max(lo, 1e-9 if dim.name != "lag" else 0.0)
    if field is None or width <= 0:
        return lo, hi, None
    nominal = float(getattr(design.airframe, field))
    grid = np.linspace(lo, hi, points)
    margin = []
    for v in grid:
        changed: dict[str, Any] = {field: float(v)}
        pred = list(predicted_poles(design, replace(design.airframe, **changed)))
        for d in design.desired:  # the retained ones are not residues
            pred.pop(int(np.argmin([abs(p - d) for p in pred])))
        margin.append(max(p.real for p in pred) - design.gamma)
    m = np.array(margin)
    crossings = [float(grid[i] + (grid[i + 1] - grid[i]) * m[i] / (m[i] - m[i + 1]))
                 for i in range(len(m) - 1) if (m[i] < 0) != (m[i + 1] < 0)]
    if not crossings:
        return lo, hi, None
    return lo, hi, min(crossings, key=lambda c: abs(c - nominal))


def _theory_boundary_text(design: LoadedDesign, dim: Dimension) -> str:
    if dim.name == "noise":
        return "not in the linear model (noise moves the measurement, not the plant)"
    if dim.name == "loss":
        return "not in the linear model (a lost setpoint holds the last one for a period)"
    lo, hi, c = theory_boundary(design, dim)
    if c is None:
        return (f"the residues stay left of gamma from {lo:.4g} to {hi:.4g} {dim.unit} "
                "(no boundary there)")
    where = "inside" if dim.lo <= c <= dim.hi else "outside"
    return (f"the residues cross gamma at {c:.4g} {dim.unit}, {where} the sampled "
            f"[{dim.lo:.4g}, {dim.hi:.4g}]")


def _fmt(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:.4g}"


def write_csv(rows: Sequence[dict[str, Any]], dims: Sequence[Dimension], path: Path) -> None:
    """One row per flight: the sampled values, status, verdict and the pole figures."""
    cols = [*CSV_FIELDS[:4], *(f"vary_{d.name}" for d in dims), *CSV_FIELDS[4:]]
    cols += [f"ident_{i}_{part}" for i in range(6) for part in ("re", "im")]
    cols += [f"pred_{i}_{part}" for i in range(6) for part in ("re", "im")]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            flat = dict(r)
            for key in ("ident", "pred"):
                for i, (re, im) in enumerate(r.get(f"{key}_poles") or []):
                    flat[f"{key}_{i}_re"], flat[f"{key}_{i}_im"] = re, im
            w.writerow(["" if flat.get(c) is None else flat.get(c, "") for c in cols])


#: How many radii each retained pole's panel of ``poles.png`` spans either side of it.
ZOOM_RADII = 3.0
_VERDICT_COLOURS = {"PASS": "tab:green", "FAIL": "tab:red", "INCONCLUSIVE": "tab:orange"}


def retained_panels(design: LoadedDesign) -> list[complex]:
    """The desired poles ``poles.png`` zooms on: each real one, and the upper pole of each
    conjugate pair (its lower twin mirrors it)."""
    return [complex(d) for d in design.desired if complex(d).imag >= 0.0]


def _flight_points(rows: Sequence[dict[str, Any]], desired: complex
                   ) -> list[tuple[str, complex | None, float | None, complex | None]]:
    """Per flight with a verdict: (verdict, identified pole, its sigma, predicted pole), the
    ones nearest ``desired`` (the identified one from the row's retained matches, else from
    all its identified poles, with no sigma; None where the row has none)."""
    out = []
    for r in rows:
        verdict = r.get("verdict") or ""
        if verdict not in _VERDICT_COLOURS:
            continue
        ident: complex | None = None
        sigma: float | None = None
        matches = [m for m in r.get("retained") or []
                   if abs(complex(*m["designed"]) - desired) < 1e-9]
        if matches:
            ident, sigma = complex(*matches[0]["identified"]), float(matches[0]["sigma"])
        elif r.get("ident_poles"):
            ident = min((complex(*q) for q in r["ident_poles"]), key=lambda q: abs(q - desired))
        pred = min((complex(*q) for q in r.get("pred_poles") or []),
                   key=lambda q: abs(q - desired), default=None)
        out.append((verdict, ident, sigma, pred))
    return out


def _plot_retained(ax: Any, rows: Sequence[dict[str, Any]], design: LoadedDesign,
                   desired: complex) -> None:
    """One retained pole at the scale of its radius: the radius circle, each flight's
    identified pole with its 3-sigma bars (coloured by verdict) and its predicted pole."""
    r = design.radius
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(desired.real + r * np.cos(t), desired.imag + r * np.sin(t), color="blue", lw=1.0)
    ax.plot([desired.real], [desired.imag], marker="o", ms=3, color="blue")
    points = _flight_points(rows, desired)
    preds = np.array([p for _v, _i, _s, p in points if p is not None])
    if preds.size:
        ax.scatter(preds.real, preds.imag, s=18, marker="+", color="tab:blue", lw=0.7)
    outside = 0
    for verdict, ident, sigma, _pred in points:
        if ident is None:
            continue
        if abs(ident - desired) > ZOOM_RADII * r:
            outside += 1
            continue
        bar = None if sigma is None else 3.0 * sigma
        ax.errorbar([ident.real], [ident.imag], xerr=bar, yerr=bar, fmt="x", ms=4, lw=0.6,
                    capsize=1.5, color=_VERDICT_COLOURS[verdict])
    span = ZOOM_RADII * r
    ax.set_xlim(desired.real - span, desired.real + span)
    ax.set_ylim(desired.imag - span, desired.imag + span)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=6)
    ax.grid(True, lw=0.3)
    note = f", {outside} beyond the panel" if outside else ""
    ax.set_title(f"{desired.real:+.3g}{desired.imag:+.3g}i (radius {r:g}){note}", fontsize=7)


def plot_poles(rows: Sequence[dict[str, Any]], design: LoadedDesign, path: Path) -> Figure:
    """Identified poles of every flight over the designed spread (Fig. 6, flown), and beside
    it one panel per retained pole at the scale of the radius (:data:`ZOOM_RADII` radii
    either side): the radius circle, each flight's identified pole with 3-sigma bars, its
    predicted pole. Returns the figure (saved to ``path``)."""
    from matplotlib.figure import Figure

    from mavquad.model import input_matrix
    from mavquad.spread import box_samples, box_vertices, pole_spread

    names = design.structure.names
    lo = np.array([design.box[n][0] for n in names])
    hi = np.array([design.box[n][1] for n in names])
    gains = np.vstack([box_vertices(lo, hi), box_samples(lo, hi, 2000,
                                                         np.random.default_rng(0))])
    spread = pole_spread(design.structure, input_matrix(design.airframe.b()), gains).ravel()
    panels = retained_panels(design)
    cols = 1 if len(panels) <= 3 else 2
    rows_n = max(1, -(-len(panels) // cols))
    fig = Figure(figsize=(7.0 + 2.6 * cols, max(5.2, 2.6 * rows_n)))
    grid = fig.add_gridspec(rows_n, 2 + cols, width_ratios=[1.35, 1.35] + [1.0] * cols)
    ax = fig.add_subplot(grid[:, :2])
    ax.scatter(spread.real, spread.imag, s=4, color="0.75", label="designed spread (certified "
               "box)")
    pred = np.array([complex(*p) for r in rows for p in (r.get("pred_poles") or [])])
    if pred.size:
        ax.scatter(pred.real, pred.imag, s=10, marker="+", color="tab:blue", lw=0.6,
                   label="predicted, each sampled plant")
    for verdict, colour in _VERDICT_COLOURS.items():
        pts = np.array([complex(*p) for r in rows if r.get("verdict") == verdict
                        for p in (r.get("ident_poles") or [])])
        if pts.size:
            ax.scatter(pts.real, pts.imag, s=14, marker="x", color=colour, lw=0.8,
                       label=f"identified, {verdict} flights")
    t = np.linspace(0, 2 * np.pi, 200)
    for i, d in enumerate(design.desired):
        ax.plot(d.real + design.radius * np.cos(t), d.imag + design.radius * np.sin(t),
                color="blue", lw=1.0, label=f"radius {design.radius:g}" if i == 0 else None)
    ax.axvline(design.gamma, color="green", lw=1.0, label=f"gamma {design.gamma:g}")
    ax.axvline(0, color="0.5", lw=0.5)
    ax.set_xlim(min(design.gamma * 4, -6.0), 0.5)
    ax.set_xlabel("real part (rad/s)")
    ax.set_ylabel("imaginary part (rad/s)")
    ax.set_title(f"{len(rows)} campaign flights: identified poles over the designed spread",
                 fontsize=9)
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper left", fontsize=7)
    for k, d in enumerate(panels):
        _plot_retained(fig.add_subplot(grid[k // cols, 2 + k % cols]), rows, design, d)
    if panels:
        fig.text(0.99, 0.005, "each retained pole: radius circle; x identified (3-sigma bars, "
                 "green PASS, red FAIL, orange INCONCLUSIVE); + predicted", fontsize=6,
                 ha="right", va="bottom")
    fig.tight_layout(rect=(0.0, 0.02, 1.0, 1.0))
    fig.savefig(path, dpi=110)
    return fig


def write_report(out: Path, cfg: CampaignConfig, design: LoadedDesign,
                 dims: Sequence[Dimension], rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Write ``report.md``, ``results.csv`` and ``poles.png`` under ``out``; return the
    summary."""
    s = summarize(rows, dims, design)
    write_csv(rows, dims, out / "results.csv")
    plot_poles(rows, design, out / "poles.png")
    th = s["theory"]
    lines = [
        "# Campaign report", "",
        f"Design: `design.json` (sha256 {design_hash(design.doc)[:16]}...), desired "
        f"poles {', '.join(f'{p.real:g}{p.imag:+g}i' for p in design.desired)}, radius "
        f"{design.radius:g}, gamma {design.gamma:g}.",
        f"Flights: {cfg.flights} lockstep SITL flights of {cfg.duration_s:g} s from roll, pitch, "
        f"yaw = {', '.join(f'{v:g}' for v in cfg.init_rad)} rad; `--vary {cfg.spec}`, "
        f"{cfg.sampler} sample, seed {cfg.seed}.", "",
        "## Result", "",
        f"- flown and pole-checked: {s['checked']} of {s['flights']}"
        f" (crashed {s['crashed']}, timed out {s['timeout']}, check failed "
        f"{s['check_failed']})",
        f"- **PASS {s['passed']}, FAIL {s['failed']}, INCONCLUSIVE {s['inconclusive']}: pass rate "
        f"{_fmt(100 * s['pass_rate'])} %** (identified poles within the radius of the desired "
        "poles and the rest left of gamma, each at 3 sigma)",
        f"- retained poles outside the radius: {s['radius_violations']} flights; "
        f"residues right of gamma: {s['gamma_violations']} flights", "",
        "## Theory and flights side by side", "",
        "For every flight the sampled plant (inertias, arm, Omega_r, actuator lag) was closed "
        "with the design's K on the flown plant (its actuator lag, the 250 Hz hold) and its poles "
        "computed (the blue crosses in `poles.png`); "
        f"{_nominal_line(design)}", "",
        f"- the sampled plant keeps the design's promise in theory (its retained poles within "
        f"{design.radius:g} of the desired ones, the rest left of gamma, exactly): "
        f"{th['pred_ok']} of {s['checked']}",
        f"- flights that landed where the design said (PASS at 3 sigma): {s['passed']}",
        f"- flights that landed on their own plant's predicted poles (each retained pole within "
        f"3 sigma): {th['pred_match']}",
        f"- theory and flight agree: {th['agree']}; theory OK but the flight FAILed: "
        f"{th['pred_ok_flew_fail']}; theory not OK but the flight PASSed (within 3 sigma): "
        f"{th['pred_fail_flew_ok']}", "",
        "## Per parameter bin", "",
        "Worst identified pole = the rightmost identified pole (largest real part) of the bin's "
        "flights; worst error = the largest distance of a retained pole from its desired one.",
        "",
    ]
    for d in dims:
        lines += [f"### {d.name} ({d.unit}), `{d.text}`", "",
                  "| bin | flights | PASS | pass rate | worst identified pole (re) | worst error |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for b in s["bins"][d.name]:
            rate = 100 * b["passed"] / b["flights"] if b["flights"] else math.nan
            lines.append(f"| [{b['lo']:.4g}, {b['hi']:.4g}] | {b['flights']} | {b['passed']} | "
                         f"{_fmt(rate)} % | {_fmt(b['worst_re'])} | "
                         f"{_fmt(b['worst_error']) if b['flights'] else '-'} |")
        lines.append("")
    lines += ["## Gamma-violation boundary", ""]
    if s["gamma_violations"] == 0:
        lines.append(f"No flight put an identified residue right of gamma = {design.gamma:g} "
                     "(at 3 sigma): no boundary inside the sampled box.")
    else:
        lines.append(f"{s['gamma_violations']} flights put a residue right of gamma. Among "
                     "them each varied quantity spans:")
        lines.append("")
        for d in dims:
            rng = s["boundary"][d.name]
            lines.append(f"- {d.name}: [{rng[0]:.4g}, {rng[1]:.4g}] {d.unit} of the sampled "
                         f"[{d.lo:.4g}, {d.hi:.4g}]" if rng else f"- {d.name}: none")
    lines += ["", "In theory (the sampled plant's predicted poles, one quantity moved from the "
              "nominal airframe at a time, over three times the sampled range):", ""]
    for d in dims:
        lines.append(f"- {d.name}: {_theory_boundary_text(design, d)}")
    broken = [r for r in rows if r.get("status") != "ok"]
    if broken:
        lines += ["", "## Flights without a verdict", ""]
        lines += [f"- {r['mcap']}: {r['status']}: {r.get('detail', '')}" for r in broken]
    lines += ["", "Files: `results.csv` (one row per flight), `poles.png`, `flights/`.", ""]
    (out / "report.md").write_text("\n".join(lines))
    return s
