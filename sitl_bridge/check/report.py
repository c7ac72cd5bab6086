"""The pole check's report: the terminal table and the pole-plane picture of a CheckResult
(or of a real stack's cascade check)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .cascadecheck import CascadeAxis
    from .poles import CheckResult

__all__ = ["format_table", "plot_cascade", "plot_check"]


def format_table(res: CheckResult) -> str:
    """The terminal report of a pole check."""
    rows = []
    if res.matches or res.residues:
        rows.append(f"{'designed pole':>18}{'identified':>22}{'error':>9}{'sigma':>8}"
                    f"  {res.z:g}-sigma bound   decision")
    for m in res.matches:
        dz = complex(*m["designed"])
        iz = complex(*m["identified"])
        rows.append(f"{dz.real:>9.3f}{dz.imag:+8.3f}i {iz.real:>12.3f}{iz.imag:+8.3f}i"
                    f"{m['error']:>9.3f}{m['sigma']:>8.4f}  [{m['bound'][0]:.3f}, "
                    f"{m['bound'][1]:.3f}]  {m['status']} (radius {res.design.radius:g})")
    for r in res.residues:
        z = complex(*r["pole"])
        rows.append(f"{'residue':>18} {z.real:>12.3f}{z.imag:+8.3f}i{'':>9}{r['sigma']:>8.4f}"
                    f"  Re in [{r['bound'][0]:.3f}, {r['bound'][1]:.3f}]  {r['status']} of "
                    f"gamma {res.design.gamma:g}")
    if res.predicted.size:
        pred = sorted(res.predicted, key=lambda p: (-p.real, abs(p.imag)))
        rows.append("flown-plant model predicts (design K, airframe lag, hold): " + ", ".join(
            f"{p.real:.3f}{p.imag:+.3f}i" for p in pred if p.imag >= 0))
    rows += [f"check {c['check']}: {'ok' if c['ok'] else 'NO'}: {c['message']}"
             for c in res.checks]
    rows.extend(f"note: {n}" for n in res.notes)
    rows.extend(f"reason: {r}" for r in res.reasons)
    mode = f", {res.mode} fit" if res.mode else ""
    rows.append(f"verdict: {res.verdict} (segments {res.segments}{mode})")
    return "\n".join(rows)


def plot_check(res: CheckResult, path: str | Path) -> None:
    """Designed vs identified poles with the gamma line and the radius circles (PNG)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.8))
    ax = fig.add_subplot()
    t = np.linspace(0, 2 * np.pi, 200)
    for i, d in enumerate(res.design.desired):
        ax.plot(d.real + res.design.radius * np.cos(t), d.imag + res.design.radius * np.sin(t),
                color="blue", lw=1, label=f"radius {res.design.radius:g}" if i == 0 else None)
    dz = np.array([complex(*p) for p in res.design.doc.get("poles", [])])
    if dz.size:
        ax.scatter(dz.real, dz.imag, marker="o", facecolors="none", edgecolors="blue",
                   label="designed poles")
    p = res.identification.poles
    if p.size:
        ax.errorbar(p.real, p.imag, xerr=res.z * res.identification.sigma, fmt="x",
                    color="red", label=f"identified ({res.z:g} sigma)")
    if res.predicted.size:
        ax.scatter(res.predicted.real, res.predicted.imag, marker="+", color="gray",
                   label="flown-plant model")
    _finish(fig, ax, res.design.gamma, f"pole check: {res.verdict}", path)


def plot_cascade(axes: list[CascadeAxis], radius: float, gamma: float, verdict: str,
                 path: str | Path) -> Figure:
    """The pole plane of a real stack's cascade check (PNG): per axis, the poles the design
    predicts on that stack with the retention radius around those that must be matched,
    the identified poles with their ``z``-sigma bars, and the gamma line; returns the
    figure drawn."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.8))
    ax = fig.add_subplot()
    t = np.linspace(0, 2 * np.pi, 200)
    colors = {"roll": "tab:red", "pitch": "tab:orange", "yaw": "tab:purple"}
    circled = False
    for a in axes:
        color = colors.get(a.axis, "black")
        for d in a.verdict.poles:
            if d.kind == "retained" and d.designed is not None:
                ax.plot(d.designed.real + radius * np.cos(t),
                        d.designed.imag + radius * np.sin(t), color="blue", lw=1,
                        label=None if circled else f"radius {radius:g}")
                circled = True
        ax.scatter(a.predicted.real, a.predicted.imag, marker="o", facecolors="none",
                   edgecolors=color, label=f"{a.axis}: predicted")
        if a.fit is not None:
            ax.errorbar(a.fit.poles.real, a.fit.poles.imag, xerr=a.verdict.z * a.fit.sigma,
                        fmt="x", color=color,
                        label=f"{a.axis}: identified ({a.verdict.z:g} sigma), "
                              f"{a.verdict.verdict}")
    _finish(fig, ax, gamma, f"pole check (cascade fit on the logged setpoint): {verdict}",
            path)
    return fig


def _finish(fig: Figure, ax: Any, gamma: float, title: str, path: str | Path) -> None:
    """The gamma line, axes, title and legend of a pole-plane figure; write it (PNG)."""
    ax.axvline(gamma, color="green", label=f"gamma {gamma:g}")
    ax.set_xlabel("real part (rad/s)")
    ax.set_ylabel("imaginary part (rad/s)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
