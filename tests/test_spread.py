from __future__ import annotations

import numpy as np
import pytest

from mavquad import spread
from mavquad.airframe import Airframe
from mavquad.charpoly import GainStructure
from mavquad.model import UncertaintySet, input_matrix
from mavquad.spread import (
    batched_poles,
    box_grid,
    box_vertices,
    closed_loop_matrices,
    diagonal_blocks,
    pole_spread,
    sort_poles,
)

TOL = 1e-8  # absolute, rad/s, for well-separated poles of magnitude <= 20


@pytest.fixture(autouse=True)
def _fresh_block_memo(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each test finds its patterns' blocks itself: the memo of ``diagonal_blocks`` is
    process-wide, and under mutmut the parent's memo would hand a mutant the original's
    blocks."""
    monkeypatch.setattr(spread, "_BLOCKS_SEEN", {})


def _reference(acl: np.ndarray) -> np.ndarray:
    return sort_poles(np.linalg.eigvals(acl))


@pytest.mark.parametrize("model", ["paper", "gyro"])
def test_matches_lapack_on_closed_loops(model: str, rng: np.random.Generator) -> None:
    af = Airframe.paper()
    st = GainStructure.paper()
    g = np.array([0.005, 0.003, 0.003, 0.0014, 0.009, 0.002]) * (
        1 + 0.2 * rng.standard_normal((2000, 6)))
    unc = UncertaintySet(model)  # type: ignore[arg-type]
    q = rng.uniform(-0.6, 0.6, (2000, 2))
    acl = closed_loop_matrices(unc.a_of_q(q), input_matrix(af.b()), st.matrix(g))
    np.testing.assert_allclose(batched_poles(acl), _reference(acl), atol=TOL, rtol=0)


@pytest.mark.parametrize("sizes", [(1, 2, 3), (4, 2), (6,), (2, 2, 2), (1, 1, 4), (5, 1)])
def test_matches_lapack_on_block_triangular(sizes: tuple[int, ...],
                                            rng: np.random.Generator) -> None:
    n = sum(sizes)
    mask = np.zeros((n, n), dtype=bool)
    start = 0
    for s in sizes:
        mask[start:start + s, start:start + s] = True
        start += s
    mask |= np.triu(rng.random((n, n)) < 0.5, 1)  # coupling one way only
    perm = rng.permutation(n)
    mask = mask[np.ix_(perm, perm)]
    acl = rng.standard_normal((500, n, n)) * mask
    blocks = diagonal_blocks(mask)
    assert sorted(len(b) for b in blocks) == sorted(sizes)
    np.testing.assert_allclose(batched_poles(acl), _reference(acl), atol=1e-7, rtol=0)


def test_repeated_roots_fall_back() -> None:
    comp = np.zeros((4, 4))
    comp[0, :] = -np.poly([-1.0, -1.0, -1.0, -1.0])[1:]
    comp[1:, :-1] = np.eye(3)
    poles = batched_poles(np.stack([comp, comp]))
    assert np.all(np.abs(poles + 1.0) < 1e-3)  # a 4-fold root is conditioned as eps^(1/4)


def test_single_matrix_and_sorting() -> None:
    p = batched_poles(np.array([[0.0, 1.0], [-8.0, -4.0]]))
    assert p.shape == (2,)
    assert p[0] == pytest.approx(-2 - 2j)
    assert p[1] == pytest.approx(-2 + 2j)
    assert list(sort_poles(np.array([-1 + 1j, -3 + 0j, -1 - 1j]))) == [-3, -1 - 1j, -1 + 1j]


def test_pole_spread_broadcasts_q() -> None:
    af = Airframe.paper()
    st = GainStructure.paper()
    unc = UncertaintySet("gyro")
    q = unc.grid(0.3)
    poles = pole_spread(st, input_matrix(af.b()), [[0.005, 0.003, 0.003, 0.0014, 0.009, 0.002]],
                        unc, q)
    assert poles.shape == (q.shape[0], 6)


def test_box_helpers() -> None:
    v = box_vertices([0, 1, 2], [1, 1, 3])
    assert v.shape == (4, 3)  # the degenerate axis counts once
    g = box_grid([0, 0], [1, 0], 5)
    assert g.shape == (5, 2)
