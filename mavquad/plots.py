"""Figures in the spirit of the paper's Figs. 3-7, always written to PNG files.

Uses matplotlib's object API (``Figure``) with the Agg canvas: no pyplot state, no window.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from .charpoly import GainStructure
from .design import LoadedDesign
from .model import UncertaintyModel, UncertaintySet, input_matrix
from .plant import closed_loop_poles
from .response import PAPER_X0, family_responses, linear_response, nonlinear_response
from .spread import box_grid, box_samples, box_vertices, pole_spread

__all__ = ["write_figures", "FIGURES"]

#: File names written by :func:`write_figures`.
FIGURES = (
    "fig3_kharitonov_spread.png",
    "fig4_retention_spread.png",
    "fig5_initial_response.png",
    "fig6_q_spread.png",
    "fig7_uncertain_response.png",
)
_ZETA = 0.707
_DPI = 120


def _decorate(ax: Axes, design: LoadedDesign | None, title: str) -> None:
    """Gamma line, zeta = 0.707 lines, desired-pole circles, labels."""
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    span = max(abs(x0), abs(y0), abs(y1), 1.0)
    if design is not None:
        ax.axvline(design.gamma, color="green", lw=1.2, label=f"gamma line s = {design.gamma:g}")
        theta = np.arccos(_ZETA)
        r = np.linspace(0, span * 1.5, 2)
        for sgn in (1, -1):
            ax.plot(-r * np.cos(theta), sgn * r * np.sin(theta), color="green", lw=0.8, ls="--",
                    label="zeta = 0.707" if sgn == 1 else None)
        t = np.linspace(0, 2 * np.pi, 200)
        for i, d in enumerate(design.desired):
            ax.plot(d.real + design.radius * np.cos(t), d.imag + design.radius * np.sin(t),
                    color="blue", lw=1.0, label=f"radius {design.radius:g} around desired"
                    if i == 0 else None)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.axvline(0, color="0.6", lw=0.6)
    ax.axhline(0, color="0.6", lw=0.6)
    ax.set_xlabel("real part (rad/s)")
    ax.set_ylabel("imaginary part (rad/s)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, lw=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", fontsize=7)


def _scatter_poles(ax: Axes, poles: NDArray[np.complex128], colour: object = "red",
                   size: float = 12.0) -> None:
    p = poles.reshape(poles.shape[0], -1) if poles.ndim > 1 else poles[None]
    if isinstance(colour, np.ndarray):
        cols = np.repeat(colour, p.shape[1], axis=0)
        ax.scatter(p.real.ravel(), p.imag.ravel(), c=cols, s=size, marker="x", lw=0.8)
    else:
        ax.scatter(p.real.ravel(), p.imag.ravel(), color=colour, s=size, marker="x", lw=0.8)


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    return path


def _fig3(design: LoadedDesign, out: Path) -> Path:
    st = GainStructure.paper()
    bm = input_matrix(design.airframe.b())
    grid = box_grid([0.0012] * 6, [0.0013] * 6, 3)
    poles = pole_spread(st, bm, grid)
    fig = Figure(figsize=(6.4, 4.8))
    ax = fig.add_subplot()
    _scatter_poles(ax, poles)
    ax.set_xlim(-6, 0.5)
    ax.set_ylim(-3.5, 3.5)
    _decorate(ax, None, "Fig. 3 style: pole spread of the Kharitonov box (16)\n"
              f"{grid.shape[0]} members (3 per gain)")
    return _save(fig, out / FIGURES[0])


def _design_box(design: LoadedDesign) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    names = design.structure.names
    lo = np.array([design.box[n][0] for n in names])
    hi = np.array([design.box[n][1] for n in names])
    return lo, hi


def _limits(ax: Axes, poles: NDArray[np.complex128], design: LoadedDesign) -> None:
    re = np.concatenate([poles.real.ravel(), [design.gamma, 0.0]])
    im = np.concatenate([poles.imag.ravel(), [0.0]])
    ax.set_xlim(re.min() - 0.5, 0.5)
    lim = max(abs(im).max(), 1.0) + 0.5
    ax.set_ylim(-lim, lim)


def _design_poles(design: LoadedDesign, gains: NDArray[np.float64],
                  unc: UncertaintySet | None = None, q: NDArray[np.float64] | None = None
                  ) -> NDArray[np.complex128]:
    """Poles of members on the design's plant: (7)-(8), or the exact flown plant (with its
    lag poles) for a flown-plant design."""
    if design.plant.is_ideal:
        return pole_spread(design.structure, input_matrix(design.airframe.b()), gains, unc, q)
    g = np.atleast_2d(gains)
    n = g.shape[0] if q is None else max(g.shape[0], q.shape[0])
    k = np.stack([design.structure.matrix(row) for row in np.broadcast_to(g, (n, g.shape[1]))])
    return closed_loop_poles(k, design.airframe.b(), design.plant, q=q,
                             model=(unc or design.uncertainty).model)


def _fig4(design: LoadedDesign, out: Path, rng: np.random.Generator) -> Path:
    lo, hi = _design_box(design)
    gains = np.vstack([box_vertices(lo, hi), box_samples(lo, hi, 20_000, rng)])
    poles = _design_poles(design, gains)
    fig = Figure(figsize=(6.4, 4.8))
    ax = fig.add_subplot()
    _scatter_poles(ax, poles)
    _limits(ax, poles, design)
    _decorate(ax, design, "Fig. 4 style: spread over the certified box\n"
              f"{gains.shape[0]} members (vertices and random)")
    return _save(fig, out / FIGURES[1])


def _fig5(design: LoadedDesign, out: Path) -> Path:
    t = np.linspace(0.0, 5.0, 1001)
    lin = linear_response(design.k, design.airframe.b(), t)
    non = nonlinear_response(design.k, design.airframe, t)
    fig = Figure(figsize=(6.4, 4.8))
    ax = fig.add_subplot()
    for idx, name, col in ((0, "roll phi", "C0"), (2, "pitch theta", "C1"), (4, "yaw psi", "C2")):
        ax.plot(t, lin.x[:, idx], color=col, label=f"{name} (linear)")
        ax.plot(t, non.x[:, idx], color=col, ls="--", label=f"{name} (nonlinear (2))")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("angle (rad)")
    ax.set_title("Fig. 5 style: initial-condition response\nphi=0.3, theta=-0.2, psi=0.1 rad",
                 fontsize=9)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    return _save(fig, out / FIGURES[2])


def _models(design: LoadedDesign) -> list[UncertaintySet]:
    """The design's uncertainty set first, then the other model with the same bounds."""
    other: UncertaintyModel = "gyro" if design.uncertainty.model == "paper" else "paper"
    return [design.uncertainty, UncertaintySet(other, design.uncertainty.q_bounds)]


def _fig6(design: LoadedDesign, out: Path) -> Path:
    gains = np.array([[design.gains[n] for n in design.structure.names]])
    fig = Figure(figsize=(11.0, 4.8))
    axes = fig.subplots(1, 2)
    for ax, unc in zip(axes, _models(design), strict=True):
        q = unc.grid(0.05)
        poles = _design_poles(design, gains, unc, q)
        colours = colormaps["viridis"](np.linspace(0, 1, q.shape[0]))
        _scatter_poles(ax, poles, colour=colours)
        _limits(ax, poles, design)
        note = " (q moves no pole)" if unc.model == "paper" else ""
        _decorate(ax, design, f"Fig. 6 style: {unc.model} A(q){note}\n{q.shape[0]} q samples "
                  "(step 0.05), one colour each")
    return _save(fig, out / FIGURES[3])


def _fig7(design: LoadedDesign, out: Path) -> Path:
    t = np.linspace(0.0, 5.0, 501)
    x0 = PAPER_X0.copy()
    x0[4] = 0.0
    fig = Figure(figsize=(11.0, 6.0))
    axes = fig.subplots(2, 2, sharex=True)
    for col, unc in enumerate(_models(design)):
        q = unc.grid(0.3)
        resp = family_responses(design.k, design.airframe.b(), t, unc, q, x0)
        colours = colormaps["viridis"](np.linspace(0, 1, len(resp)))
        for r, c in zip(resp, colours, strict=True):
            axes[0, col].plot(t, r.x[:, 0], color=c, lw=0.8)
            axes[1, col].plot(t, r.x[:, 2], color=c, lw=0.8)
        axes[0, col].set_title(f"Fig. 7 style: {len(resp)} members, {unc.model} A(q)",
                               fontsize=9)
        axes[0, col].set_ylabel("roll phi (rad)")
        axes[1, col].set_ylabel("pitch theta (rad)")
        axes[1, col].set_xlabel("time (s)")
        for ax in axes[:, col]:
            ax.grid(True, lw=0.3)
    return _save(fig, out / FIGURES[4])


def write_figures(design: LoadedDesign, out_dir: str | Path, *, seed: int = 0) -> list[Path]:
    """Write Figs. 3-7 style PNGs for a design into ``out_dir`` (created if needed).

    Returns
    -------
    list of pathlib.Path
        The files written, in :data:`FIGURES` order.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    return [_fig3(design, out), _fig4(design, out, rng), _fig5(design, out), _fig6(design, out),
            _fig7(design, out)]
