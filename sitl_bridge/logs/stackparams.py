"""The gains a log's own parameters fly: PX4 ``MC_*`` / ArduPilot ``ATC_*`` read from the
log, inverted through an airframe to K (:func:`sitl_bridge.params.gains.params_to_k`, linear regime,
I / D / FF ignored), and the closed-loop poles of that K on the design model (7)-(8)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from mavquad.airframe import Airframe
from mavquad.design import LoadedDesign
from mavquad.plant import DEFAULT_RATE_HZ, FlownPlant
from mavquad.plant import closed_loop_poles as plant_poles

from ..link.flavors import Flavor
from ..params.gains import AXIS_NAMES, k_to_params, params_to_k

__all__ = ["stack_flavor", "log_gains", "closed_loop_poles", "param_differences",
           "REL_TOLERANCE"]

#: Parameters within this relative difference count as the design's (float32 storage,
#: ground-station rounding).
REL_TOLERANCE = 0.01


def stack_flavor(params: Mapping[str, float]) -> Flavor | None:
    """``"px4"`` or ``"ardupilot"`` by which attitude parameters the log holds, else None."""
    for flavor in ("px4", "ardupilot"):
        names = [n for pair in AXIS_NAMES[flavor] for n in (pair[0], pair[1] + "P")]
        if all(n in params for n in names):
            return flavor
    return None


def log_gains(params: Mapping[str, float], airframe: Airframe
              ) -> tuple[Flavor, NDArray[np.float64]] | None:
    """The flavor and K (3x6, N per rad and N per rad/s) the log's parameters fly, or None
    when it holds no complete set of attitude parameters."""
    flavor = stack_flavor(params)
    if flavor is None:
        return None
    return flavor, params_to_k(dict(params), airframe, flavor)


def closed_loop_poles(k: NDArray[np.float64], airframe: Airframe) -> NDArray[np.complex128]:
    """Poles of ``u = -K x`` on the flown plant of ``airframe`` (its actuator lag, a 250 Hz
    hold: :mod:`mavquad.plant`, as the design predicts them), rad/s, sorted by real part.

    The stacks' D terms, filters and integrators are not in this model.
    """
    plant = FlownPlant(airframe.actuator_tau_s, DEFAULT_RATE_HZ, 0)
    poles = plant_poles(np.asarray(k, dtype=float), airframe.b(), plant)[0]
    return np.asarray(sorted(poles, key=lambda z: (z.real, z.imag)), dtype=complex)


def param_differences(params: Mapping[str, float], design: LoadedDesign, flavor: Flavor
                      ) -> list[str]:
    """Lines naming each attitude parameter where the log differs from the design's export."""
    want = k_to_params(design.k, design.airframe, flavor)
    out = []
    for name, value in want.items():
        if name not in params:
            continue
        got = float(params[name])
        scale = max(abs(value), abs(got), 1e-9)
        if abs(got - value) / scale > REL_TOLERANCE and not (name.endswith("I") and
                                                               abs(got) <= 0.011 >= value):
            out.append(f"{name} = {got:.6g} in the log, {value:.6g} in the design")
    return out
