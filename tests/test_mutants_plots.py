"""Tests written against the mutants of ``mavquad/plots.py`` (#17, ``make mutate
MODULE=mavquad/plots.py``): each figure's artists and data, read from the matplotlib Figure
itself (not the PNG's bytes), against values computed here.

References computed here: the poles of the paper's plant (7)-(8) under the decoupled K (9)
axis by axis by the quadratic formula (s^2 + b k_rate s + b k_angle), or, with q, as LAPACK's
eigenvalues of A(q) - B K written out here (three double integrators, q at the model's two
positions); the responses as scipy's ``expm`` of the closed-loop matrix applied to the
initial state; the damping-ratio lines, circles, limits, labels and colours by hand. The
figures are taken from ``plots._save`` (wrapped to keep the Figure and skip the PNG); what
``_save`` itself does (layout, size, dpi, file) is tested on its own.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.markers import MarkerStyle
from scipy.linalg import expm
from scipy.spatial import cKDTree

from mavquad import plots
from mavquad.design import LoadedDesign, design_from_dict
from mavquad.model import UncertaintySet
from mavquad.plant import FlownPlant, closed_loop_poles
from mavquad.spread import box_samples, box_vertices

DOC = json.loads((Path(__file__).resolve().parents[1] / "logs" / "design-px4.json").read_text())
ZETA = 0.707


@pytest.fixture(scope="module")
def flown() -> LoadedDesign:
    """The repository's reference design (the flown plant, gyro q model)."""
    return design_from_dict(DOC)


@pytest.fixture(scope="module")
def ideal(flown: LoadedDesign) -> LoadedDesign:
    """The same gains on the paper's plant (7)-(8): poles in closed form."""
    return dataclasses.replace(flown, plant=FlownPlant.ideal())


@pytest.fixture
def figures(monkeypatch: pytest.MonkeyPatch) -> list[Figure]:
    """Every Figure the module finishes, in order, instead of a PNG file."""
    got: list[Figure] = []

    def keep(fig: Figure, path: Path) -> Path:
        got.append(fig)
        return path

    monkeypatch.setattr(plots, "_save", keep)
    return got


def _axis_poles(b: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """Poles (n, 6) of the decoupled plant, axis i: s^2 + b_i k_{2i+2} s + b_i k_{2i+1}."""
    out = []
    for i in range(3):
        c1, c0 = b[i] * gains[:, 2 * i + 1], b[i] * gains[:, 2 * i]
        disc = np.sqrt((c1 ** 2 - 4 * c0).astype(complex))
        out += [(-c1 + disc) / 2, (-c1 - disc) / 2]
    return np.column_stack(out)


def _a_minus_bk(unc: UncertaintySet, q: np.ndarray, k: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A(q) - B K per q row: double integrators, q_j added at the model's position j."""
    a = np.zeros((q.shape[0], 6, 6))
    a[:, 0, 1] = a[:, 2, 3] = a[:, 4, 5] = 1.0
    for j, (r, c) in enumerate(unc.positions):
        a[:, r, c] += q[:, j]
    bm = np.zeros((6, 3))
    bm[1, 0], bm[3, 1], bm[5, 2] = b
    return a - bm @ k


def _same_points(drawn: np.ndarray, want: np.ndarray, tol: float) -> None:
    """The scatter's points are the wanted poles (as sets of points, both ways)."""
    want_xy = np.column_stack([want.real.ravel(), want.imag.ravel()])
    assert drawn.shape == want_xy.shape
    assert cKDTree(want_xy).query(drawn)[0].max() < tol
    assert cKDTree(drawn).query(want_xy)[0].max() < tol


def _check_frame(ax: Any, title: str) -> None:
    """The labels, axes lines at 0 and grid every pole-plane figure has."""
    assert ax.get_xlabel() == "real part (rad/s)"
    assert ax.get_ylabel() == "imaginary part (rad/s)"
    assert ax.get_title() == title
    assert ax.title.get_fontsize() == 9
    zero = [ln for ln in ax.lines if to_rgba(ln.get_color()) == to_rgba("0.6")]
    assert len(zero) == 2
    assert {ln.get_linewidth() for ln in zero} == {0.6}
    assert sorted(tuple(ln.get_xdata()) for ln in zero) == [(0, 0), (0, 1)]
    assert sorted(tuple(ln.get_ydata()) for ln in zero) == [(0, 0), (0, 1)]
    assert ax.xaxis.get_gridlines()[0].get_visible()
    assert ax.xaxis.get_gridlines()[0].get_linewidth() == 0.3


# -- the helpers --------------------------------------------------------------------------

def test_save_lays_out_and_writes_a_png_of_figsize_times_dpi(tmp_path: Path) -> None:
    from matplotlib.image import imread

    fig = Figure(figsize=(2.0, 1.5))
    ax = fig.add_subplot()
    ax.set_title("t")
    ax.set_xlabel("x")
    before = ax.get_position().bounds
    path = tmp_path / "a.png"
    assert plots._save(fig, path) == path
    assert imread(path).shape[:2] == (180, 240)  # 1.5 x 120 by 2 x 120 pixels
    assert ax.get_position().bounds != before  # tight_layout moved the axes


def test_scatter_poles_draws_each_pole_as_a_cross_in_one_colour_or_one_per_member() -> None:
    fig = Figure()
    ax = fig.add_subplot()
    poles = np.array([[-1 + 2j, -3 - 1j], [-2 + 0j, -5 + 4j]])
    colours = np.array([[0.1, 0.2, 0.3, 1.0], [0.4, 0.5, 0.6, 1.0]])
    plots._scatter_poles(ax, poles, colour=colours, size=7.0)
    plots._scatter_poles(ax, np.array([-4 + 1j, -6 + 0j]))  # one member, the default red
    many, one = ax.collections
    np.testing.assert_array_equal(many.get_offsets(), [[-1, 2], [-3, -1], [-2, 0], [-5, 4]])
    np.testing.assert_array_equal(many.get_facecolors(), np.repeat(colours, 2, axis=0))
    assert list(many.get_sizes()) == [7.0]
    np.testing.assert_array_equal(one.get_offsets(), [[-4, 1], [-6, 0]])
    np.testing.assert_array_equal(one.get_facecolors(), [to_rgba("red")])
    assert list(one.get_sizes()) == [12.0]
    marker = MarkerStyle("x")
    cross = marker.get_path().transformed(marker.get_transform()).vertices
    for coll in (many, one):
        np.testing.assert_array_equal(coll.get_paths()[0].vertices, cross)
        assert list(coll.get_linewidths()) == [0.8]


def test_decorate_draws_the_gamma_line_the_damping_lines_and_the_circles(
        ideal: LoadedDesign) -> None:
    fig = Figure()
    ax = fig.add_subplot()
    ax.set_xlim(-12.0, 1.0)
    ax.set_ylim(-4.0, 5.0)
    plots._decorate(ax, ideal, "T")
    assert ax.get_xlim() == (-12.0, 1.0)
    assert ax.get_ylim() == (-4.0, 5.0)
    _check_frame(ax, "T")
    green = [ln for ln in ax.lines if ln.get_color() == "green"]
    gamma = [ln for ln in green if ln.get_linestyle() == "-"]
    assert len(gamma) == 1
    assert tuple(gamma[0].get_xdata()) == (ideal.gamma, ideal.gamma)
    assert gamma[0].get_linewidth() == 1.2
    assert gamma[0].get_label() == f"gamma line s = {ideal.gamma:g}"
    zeta = [ln for ln in green if ln.get_linestyle() == "--"]
    assert len(zeta) == 2
    ends = []
    for ln in zeta:
        x, y = np.asarray(ln.get_xdata()), np.asarray(ln.get_ydata())
        assert (x[0], y[0]) == (0.0, 0.0)
        length = np.hypot(x[1], y[1])
        assert length == pytest.approx(1.5 * 12.0)  # 1.5 x the largest |limit|
        assert -x[1] / length == pytest.approx(ZETA)  # damping ratio cos(angle) = 0.707
        assert ln.get_linewidth() == 0.8
        ends.append(np.sign(y[1]))
    assert sorted(ends) == [-1.0, 1.0]
    assert [ln.get_label() for ln in zeta][0] == "zeta = 0.707"
    assert zeta[1].get_label().startswith("_")  # not in the legend
    circles = [ln for ln in ax.lines if ln.get_color() == "blue"]
    assert len(circles) == len(ideal.desired)
    for ln, d in zip(circles, ideal.desired, strict=True):
        z = np.asarray(ln.get_xdata()) + 1j * np.asarray(ln.get_ydata())
        assert z.size == 200
        np.testing.assert_allclose(np.abs(z - d), ideal.radius, rtol=1e-12)
        assert z[0] == pytest.approx(z[-1])  # a closed circle
        assert np.angle(z - d).max() > 3.1
        assert np.angle(z - d).min() < -3.1
        assert ln.get_linewidth() == 1.0
    assert circles[0].get_label() == f"radius {ideal.radius:g} around desired"
    assert all(c.get_label().startswith("_") for c in circles[1:])
    legend = ax.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == [
        f"gamma line s = {ideal.gamma:g}", "zeta = 0.707",
        f"radius {ideal.radius:g} around desired"]
    assert legend._loc == 2  # upper left
    assert legend.get_texts()[0].get_fontsize() == 7


def test_decorate_without_a_design_has_no_legend_and_spans_at_least_one() -> None:
    fig = Figure()
    ax = fig.add_subplot()
    ax.set_xlim(-0.2, 0.1)
    ax.set_ylim(-0.3, 0.4)
    plots._decorate(ax, None, "U")
    assert ax.get_legend() is None
    assert len(ax.lines) == 2
    _check_frame(ax, "U")
    assert ax.get_xlim() == (-0.2, 0.1)


def test_decorate_damping_lines_span_the_largest_limit(ideal: LoadedDesign) -> None:
    cases = [((-2.0, 1.0), (-7.0, 3.0), 7.0), ((-2.0, 1.0), (-3.0, 9.0), 9.0),
             ((-0.5, 1.0), (-0.3, 0.2), 1.0)]
    for xlim, ylim, span in cases:
        ax = Figure().add_subplot()
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        plots._decorate(ax, ideal, "T")
        zeta = [ln for ln in ax.lines if ln.get_linestyle() == "--"]
        x, y = zeta[0].get_xdata(), zeta[0].get_ydata()
        assert np.hypot(x[1], y[1]) == pytest.approx(1.5 * span)


def test_limits_hold_every_pole_the_gamma_line_and_the_origin(ideal: LoadedDesign) -> None:
    ax = Figure().add_subplot()
    plots._limits(ax, np.array([[-5 + 2j, -1 - 3j]]), ideal)
    assert ax.get_xlim() == (min(-5.0, ideal.gamma) - 0.5, 0.5)
    assert ax.get_ylim() == (-3.5, 3.5)
    ax = Figure().add_subplot()
    far = dataclasses.replace(ideal, gamma=-8.0)
    plots._limits(ax, np.array([-1 + 0.2j, -2 - 0.1j]), far)
    assert ax.get_xlim() == (-8.5, 0.5)  # the gamma line is further left than any pole
    assert ax.get_ylim() == (-1.5, 1.5)  # at least 1 + 0.5
    ax = Figure().add_subplot()
    plots._limits(ax, np.array([3 + 0.2j]), ideal)  # a pole right of 0
    assert ax.get_xlim() == (ideal.gamma - 0.5, 0.5)


def test_design_box_is_in_structure_order(flown: LoadedDesign) -> None:
    lo, hi = plots._design_box(flown)
    names = flown.structure.names
    np.testing.assert_array_equal(lo, [DOC["box"][n][0] for n in names])
    np.testing.assert_array_equal(hi, [DOC["box"][n][1] for n in names])


def test_design_poles_on_the_paper_plant_by_the_quadratic_formula(ideal: LoadedDesign) -> None:
    names = ideal.structure.names
    gains = np.array([[ideal.gains[n] for n in names], [1.1 * ideal.gains[n] for n in names]])
    b = ideal.airframe.b()
    _same_points(np.column_stack([(p := plots._design_poles(ideal, gains)).real.ravel(),
                                  p.imag.ravel()]), _axis_poles(b, gains), 1e-9)
    q = np.array([[0.3, -0.2], [-0.5, 0.6]])
    unc = UncertaintySet("paper", ((-0.6, 0.6), (-0.6, 0.6)))
    p = plots._design_poles(ideal, gains[:1], unc, q)
    assert p.shape == (2, 6)
    want = np.linalg.eigvals(_a_minus_bk(unc, q, ideal.k, b))
    for row, ref in zip(p, want, strict=True):
        _same_points(np.column_stack([row.real, row.imag]), ref, 1e-8)


def test_design_poles_on_the_flown_plant_are_the_sampled_loops(flown: LoadedDesign) -> None:
    names = flown.structure.names
    g = np.array([flown.gains[n] for n in names])
    k = np.zeros((3, 6))  # K of (9) written out: axis i's two gains on its own two states
    for i in range(3):
        k[i, 2 * i], k[i, 2 * i + 1] = g[2 * i], g[2 * i + 1]
    b = flown.airframe.b()
    two = np.vstack([g, 1.2 * g])
    k2 = np.stack([k, 1.2 * k])
    p = plots._design_poles(flown, two)
    np.testing.assert_allclose(p, closed_loop_poles(k2, b, flown.plant, q=None,
                                                    model=flown.uncertainty.model), atol=1e-9)
    # one gain row against three q rows: broadcast to three members, on the set's own model
    q = np.array([[0.0, 0.0], [0.5, -0.5], [-0.6, 0.6]])
    for model in ("paper", "gyro"):
        unc = UncertaintySet(model, ((-0.6, 0.6), (-0.6, 0.6)))
        p = plots._design_poles(flown, g[None], unc, q)
        want = closed_loop_poles(np.stack([k] * 3), b, flown.plant, q=q, model=model)
        np.testing.assert_allclose(p, want, atol=1e-9)
    other = closed_loop_poles(np.stack([k] * 3), b, flown.plant, q=q, model="paper")
    gyro = plots._design_poles(flown, g[None], UncertaintySet("gyro", ((-0.6, 0.6),) * 2), q)
    assert np.abs(np.sort_complex(gyro[2]) - np.sort_complex(other[2])).max() > 1e-3


def test_models_are_the_designs_set_then_the_other_with_the_same_bounds(
        ideal: LoadedDesign) -> None:
    for model, other in (("gyro", "paper"), ("paper", "gyro")):
        unc = UncertaintySet(model, ((-0.2, 0.3), (-0.1, 0.4)))
        first, second = plots._models(dataclasses.replace(ideal, uncertainty=unc))
        assert first == unc
        assert second == UncertaintySet(other, ((-0.2, 0.3), (-0.1, 0.4)))


# -- the figures --------------------------------------------------------------------------

def test_fig3_is_the_spread_of_the_kharitonov_box_grid(ideal: LoadedDesign, figures: list[Figure],
                                                      tmp_path: Path) -> None:
    assert plots._fig3(ideal, tmp_path) == tmp_path / "fig3_kharitonov_spread.png"
    (fig,) = figures
    assert tuple(fig.get_size_inches()) == (6.4, 4.8)
    (ax,) = fig.axes
    levels = np.array([0.0012, 0.00125, 0.0013])  # 3 per gain over [0.0012, 0.0013]
    gains = np.array(np.meshgrid(*[levels] * 6, indexing="ij")).reshape(6, -1).T
    (coll,) = ax.collections
    _same_points(coll.get_offsets(), _axis_poles(ideal.airframe.b(), gains), 1e-9)
    np.testing.assert_array_equal(coll.get_facecolors(), [to_rgba("red")])
    assert ax.get_xlim() == (-6.0, 0.5)
    assert ax.get_ylim() == (-3.5, 3.5)
    assert ax.get_legend() is None
    _check_frame(ax, "Fig. 3 style: pole spread of the Kharitonov box (16)\n"
                     "729 members (3 per gain)")


def test_fig4_is_the_spread_over_the_design_box(ideal: LoadedDesign, figures: list[Figure],
                                               tmp_path: Path) -> None:
    out = plots._fig4(ideal, tmp_path, np.random.default_rng(7))
    assert out == tmp_path / "fig4_retention_spread.png"
    (fig,) = figures
    assert tuple(fig.get_size_inches()) == (6.4, 4.8)
    (ax,) = fig.axes
    names = ideal.structure.names
    lo = np.array([DOC["box"][n][0] for n in names])
    hi = np.array([DOC["box"][n][1] for n in names])
    gains = np.vstack([box_vertices(lo, hi), box_samples(lo, hi, 20_000,
                                                         np.random.default_rng(7))])
    want = _axis_poles(ideal.airframe.b(), gains)
    (coll,) = ax.collections
    _same_points(coll.get_offsets(), want, 1e-9)
    assert ax.get_xlim() == pytest.approx((min(want.real.min(), ideal.gamma) - 0.5, 0.5))
    lim = max(np.abs(want.imag).max(), 1.0) + 0.5
    assert ax.get_ylim() == pytest.approx((-lim, lim))
    assert ax.get_legend() is not None  # the design's lines
    _check_frame(ax, "Fig. 4 style: spread over the certified box\n"
                     "20064 members (vertices and random)")


def _response(acl: np.ndarray, x0: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.array([expm(acl * ti) @ x0 for ti in t])


def test_fig5_draws_the_linear_and_the_nonlinear_response_of_each_angle(
        ideal: LoadedDesign, figures: list[Figure], tmp_path: Path) -> None:
    from mavquad.response import nonlinear_response

    assert plots._fig5(ideal, tmp_path) == tmp_path / "fig5_initial_response.png"
    (fig,) = figures
    assert tuple(fig.get_size_inches()) == (6.4, 4.8)
    (ax,) = fig.axes
    t = np.linspace(0.0, 5.0, 1001)
    x0 = np.array([0.3, 0.0, -0.2, 0.0, 0.1, 0.0])
    lin = _response(_a_minus_bk(ideal.uncertainty, np.zeros((1, 2)), ideal.k,
                                ideal.airframe.b())[0], x0, t[::50])
    non = nonlinear_response(ideal.k, ideal.airframe, t)
    assert len(ax.lines) == 6
    for n, (idx, name, col) in enumerate(((0, "roll phi", "C0"), (2, "pitch theta", "C1"),
                                          (4, "yaw psi", "C2"))):
        linear, nonlinear = ax.lines[2 * n], ax.lines[2 * n + 1]
        for ln in (linear, nonlinear):
            np.testing.assert_array_equal(ln.get_xdata(), t)
            assert ln.get_color() == col
        np.testing.assert_allclose(linear.get_ydata()[::50], lin[:, idx], atol=1e-5)
        np.testing.assert_array_equal(nonlinear.get_ydata(), non.x[:, idx])
        assert linear.get_label() == f"{name} (linear)"
        assert nonlinear.get_label() == f"{name} (nonlinear (2))"
        assert linear.get_linestyle() == "-"
        assert nonlinear.get_linestyle() == "--"
    assert ax.get_xlabel() == "time (s)"
    assert ax.get_ylabel() == "angle (rad)"
    assert ax.get_title() == ("Fig. 5 style: initial-condition response\n"
                              "phi=0.3, theta=-0.2, psi=0.1 rad")
    assert ax.title.get_fontsize() == 9
    assert ax.xaxis.get_gridlines()[0].get_visible()
    assert ax.xaxis.get_gridlines()[0].get_linewidth() == 0.3
    legend = ax.get_legend()
    assert len(legend.get_texts()) == 6
    assert legend.get_texts()[0].get_fontsize() == 7


def test_fig6_is_the_q_spread_of_both_models_one_colour_per_q(
        ideal: LoadedDesign, figures: list[Figure], tmp_path: Path) -> None:
    from matplotlib import colormaps

    assert plots._fig6(ideal, tmp_path) == tmp_path / "fig6_q_spread.png"
    (fig,) = figures
    assert tuple(fig.get_size_inches()) == (11.0, 4.8)
    assert len(fig.axes) == 2
    left, right = (ax.get_position() for ax in fig.axes)
    assert left.x1 <= right.x0
    assert (left.y0, left.y1) == (right.y0, right.y1)
    b = ideal.airframe.b()
    step_n = 25  # [-0.6, 0.6] in steps of 0.05, ends included
    axis = np.linspace(-0.6, 0.6, step_n)
    q = np.column_stack([np.repeat(axis, step_n), np.tile(axis, step_n)])
    for ax, model in zip(fig.axes, ("gyro", "paper"), strict=True):
        unc = UncertaintySet(model, ((-0.6, 0.6), (-0.6, 0.6)))
        want = np.linalg.eigvals(_a_minus_bk(unc, q, ideal.k, b))
        (coll,) = ax.collections
        _same_points(coll.get_offsets(), want, 1e-7)
        colours = colormaps["viridis"](np.linspace(0, 1, q.shape[0]))
        np.testing.assert_array_equal(coll.get_facecolors(), np.repeat(colours, 6, axis=0))
        note = " (q moves no pole)" if model == "paper" else ""
        _check_frame(ax, f"Fig. 6 style: {model} A(q){note}\n625 q samples (step 0.05), "
                         "one colour each")
        lim = max(np.abs(want.imag).max(), 1.0) + 0.5
        assert ax.get_ylim() == pytest.approx((-lim, lim))
        # the design's gamma line, damping lines and circles (the legend names them)
        assert [t.get_text() for t in ax.get_legend().get_texts()] == [
            f"gamma line s = {ideal.gamma:g}", "zeta = 0.707",
            f"radius {ideal.radius:g} around desired"]


def test_fig7_draws_roll_and_pitch_of_every_member_of_both_models(
        ideal: LoadedDesign, figures: list[Figure], tmp_path: Path) -> None:
    from matplotlib import colormaps

    assert plots._fig7(ideal, tmp_path) == tmp_path / "fig7_uncertain_response.png"
    (fig,) = figures
    assert tuple(fig.get_size_inches()) == (11.0, 6.0)
    axes = np.array(fig.axes).reshape(2, 2)
    t = np.linspace(0.0, 5.0, 501)
    x0 = np.array([0.3, 0.0, -0.2, 0.0, 0.0, 0.0])  # the paper's, yaw at 0
    axis = np.linspace(-0.6, 0.6, 5)  # step 0.3
    q = np.column_stack([np.repeat(axis, 5), np.tile(axis, 5)])
    b = ideal.airframe.b()
    colours = colormaps["viridis"](np.linspace(0, 1, 25))
    for col, model in enumerate(("gyro", "paper")):
        unc = UncertaintySet(model, ((-0.6, 0.6), (-0.6, 0.6)))
        acl = _a_minus_bk(unc, q, ideal.k, b)
        top, bottom = axes[0, col], axes[1, col]
        assert len(top.lines) == len(bottom.lines) == 25
        for m in (0, 7, 24):
            want = _response(acl[m], x0, t[::100])
            np.testing.assert_allclose(top.lines[m].get_ydata()[::100], want[:, 0], atol=1e-5)
            np.testing.assert_allclose(bottom.lines[m].get_ydata()[::100], want[:, 2],
                                       atol=1e-5)
        for ln_top, ln_bottom, c in zip(top.lines, bottom.lines, colours, strict=True):
            np.testing.assert_array_equal(ln_top.get_xdata(), t)
            np.testing.assert_array_equal(ln_bottom.get_xdata(), t)
            assert to_rgba(ln_top.get_color()) == tuple(c)
            assert to_rgba(ln_bottom.get_color()) == tuple(c)
            assert ln_top.get_linewidth() == ln_bottom.get_linewidth() == 0.8
        assert top.get_title() == f"Fig. 7 style: 25 members, {model} A(q)"
        assert top.title.get_fontsize() == 9
        assert top.get_ylabel() == "roll phi (rad)"
        assert bottom.get_ylabel() == "pitch theta (rad)"
        assert bottom.get_xlabel() == "time (s)"
        for ax in (top, bottom):
            assert ax.xaxis.get_gridlines()[0].get_visible()
            assert ax.xaxis.get_gridlines()[0].get_linewidth() == 0.3
    assert axes[0, 0].get_shared_x_axes().joined(axes[0, 0], axes[1, 1])


def test_write_figures_makes_the_directory_and_returns_the_five_in_order(
        ideal: LoadedDesign, figures: list[Figure], tmp_path: Path) -> None:
    out = tmp_path / "a" / "b"
    paths = plots.write_figures(ideal, out)
    assert out.is_dir()
    assert paths == [out / name for name in plots.FIGURES]
    assert plots.FIGURES == ("fig3_kharitonov_spread.png", "fig4_retention_spread.png",
                             "fig5_initial_response.png", "fig6_q_spread.png",
                             "fig7_uncertain_response.png")
    assert len(figures) == 5
    # the default seed is 0: fig4's random members are default_rng(0)'s
    names = ideal.structure.names
    lo = np.array([DOC["box"][n][0] for n in names])
    hi = np.array([DOC["box"][n][1] for n in names])
    first = box_samples(lo, hi, 20_000, np.random.default_rng(0))[:1]
    drawn = figures[1].axes[0].collections[0].get_offsets()[64 * 6: 65 * 6]
    _same_points(drawn, _axis_poles(ideal.airframe.b(), first), 1e-9)
    again = plots.write_figures(ideal, out, seed=3)  # an existing directory is fine
    assert again == paths
    other = box_samples(lo, hi, 20_000, np.random.default_rng(3))[:1]
    _same_points(figures[6].axes[0].collections[0].get_offsets()[64 * 6: 65 * 6],
                 _axis_poles(ideal.airframe.b(), other), 1e-9)


def test_decorate_keeps_the_limits_the_poles_had_when_autoscaling_is_on(
        ideal: LoadedDesign) -> None:
    """On axes still autoscaling, the damping lines (to 1.5 x the largest limit) and the
    circles would widen the view: _decorate puts back the limits it found."""
    ax = Figure().add_subplot()
    ax.scatter([-6.0, -2.5, -1.0], [-1.5, 2.0, 0.5])
    before = (ax.get_xlim(), ax.get_ylim())
    assert before[0][1] < 0  # the view ends left of 0, where the damping lines start
    plots._decorate(ax, ideal, "T")
    assert (ax.get_xlim(), ax.get_ylim()) == before
