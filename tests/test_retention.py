from __future__ import annotations

import numpy as np
import pytest

from mavquad.airframe import Airframe
from mavquad.charpoly import GainStructure
from mavquad.errors import DesignInputError, InfeasibleDesign, StructureError
from mavquad.model import input_matrix
from mavquad.retention import DesignSpec, design_retention, plan_axes, retention_margins
from mavquad.spread import pole_spread, sort_poles

AF = Airframe.paper()
DESIRED = np.array([-2 + 2j, -2 - 2j, -3])


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"desired": (1 + 2j, 1 - 2j, -3)}, r"desired pole 1\+2i is not in the open left half"),
    ({"desired": (-2 + 2j, -3)}, "has no conjugate"),
    ({"gamma": -1.0}, r"gamma line -1 is right of desired pole -3"),
    ({"gamma": -2.5}, r"gamma line -2.5 is right of desired pole -3"),
    ({"radius": 0.0}, "radius must be positive"),
    ({"radius": 1.5}, "closer than 2 x radius"),
    ({"fixed": {"k7": 0.1}}, "unknown gain 'k7'"),
    ({"desired": ()}, "at least one desired pole"),
])
def test_spec_rejects_bad_input(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(DesignInputError, match=match):
        DesignSpec(AF, **kwargs)  # type: ignore[arg-type]


def test_paper_fixed_gains_are_infeasible_and_say_why() -> None:
    with pytest.raises(InfeasibleDesign, match=r"roll axis: residue pole -2.0216 is not left"):
        plan_axes(DesignSpec(AF, fixed={"k1": 0.005, "k2": 0.003}))


def test_default_retention_is_exact() -> None:
    ret = design_retention(DesignSpec(AF))
    st = GainStructure.paper()
    poles = pole_spread(st, input_matrix(AF.b()), [[ret.gains[n] for n in st.names]])[0]
    shift, residue_re = retention_margins(poles[None, :], DESIRED)
    assert shift[0] < 1e-9
    assert residue_re[0] < -3.0
    assert ret.retention_error < 1e-9
    np.testing.assert_allclose(sort_poles(poles), sort_poles(ret.poles), atol=1e-12)
    band_lo, band_hi = DesignSpec(AF).band
    assert all(band_lo - 1e-9 <= z.real <= band_hi + 1e-9 for z in ret.residues)
    assert ret.uniform_half_width > 0


def test_one_fixed_gain_is_kept_exactly() -> None:
    ret = design_retention(DesignSpec(AF, fixed={"k1": 0.005}))
    assert ret.gains["k1"] == 0.005
    st = GainStructure.paper()
    poles = pole_spread(st, input_matrix(AF.b()), [[ret.gains[n] for n in st.names]])[0]
    shift, residue_re = retention_margins(poles[None, :], DESIRED)
    assert shift[0] < 1e-9
    assert residue_re[0] < -3.0


def test_coupled_structure_is_refused() -> None:
    layout = (("k1", "k2", "k7", None, None, None),) + GainStructure.paper().layout[1:]
    with pytest.raises(StructureError, match="gain k7 couples roll to state 3"):
        plan_axes(DesignSpec(AF, structure=GainStructure(layout)))


def test_retention_margins_matching() -> None:
    poles = np.array([[-2 + 2.05j, -2 - 2.05j, -3.02, -5, -6, -2.9]])
    shift, res = retention_margins(poles, DESIRED)
    assert shift[0] == pytest.approx(0.05)
    assert res[0] == pytest.approx(-2.9 if abs(-2.9 + 3) > abs(-3.02 + 3) else -3.02)
