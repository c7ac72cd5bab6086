"""A campaign's configuration and its planned flights: the points of the uncertainty set, their
seeds, and the poles the design promises at each."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from mavquad.airframe import Airframe
from mavquad.design import LoadedDesign, design_hash
from mavquad.plant import DEFAULT_RATE_HZ, FlownPlant, closed_loop_poles

from .vary import Dimension, parse_spec, sample

__all__ = ["CampaignConfig", "FlightPlan", "plan_flights", "predicted_poles", "airframe_toml",
           "NOISE_PARAMS"]


#: Default noise levels of the vehicle (SIM_NOISE_ATT rad, SIM_NOISE_GYR rad/s); ``noise``
#: multiplies them.
NOISE_PARAMS = ("SIM_NOISE_ATT", "SIM_NOISE_GYR")


@dataclass(frozen=True)
class CampaignConfig:
    """What a campaign flies. ``spec`` follows :mod:`sitl_bridge.campaign.vary`."""

    flights: int
    spec: str
    seed: int = 0
    sampler: str = "lhs"
    duration_s: float = 10.0
    init_rad: tuple[float, float, float] = (0.3, -0.2, 0.1)
    timeout_s: float = 120.0
    #: fly loss-free flights on warm workers (:mod:`sitl_bridge.campaign.warm`)
    warm: bool = True

    def identity(self, design_doc: dict[str, Any]) -> dict[str, Any]:
        """What must match for a rerun to resume (not the timeout, nor warm or cold)."""
        d = asdict(self)
        d.pop("timeout_s")
        d.pop("warm")
        d["init_rad"] = list(self.init_rad)
        d["design_sha256"] = design_hash(design_doc)
        return d


@dataclass(frozen=True)
class FlightPlan:
    """One flight: its index, the sampled point and the vehicle's noise seed."""

    index: int
    point: dict[str, float]
    seed: int

    @property
    def stem(self) -> str:
        """File name stem under ``DIR/flights``."""
        return f"flight_{self.index:04d}"


def plan_flights(cfg: CampaignConfig, design: LoadedDesign) -> tuple[list[Dimension],
                                                                     list[FlightPlan]]:
    """The dimensions of the SPEC and one plan per flight (pure, seeded)."""
    dims = parse_spec(cfg.spec, design.airframe, design)
    points = sample(dims, cfg.flights, cfg.seed, cfg.sampler)
    return dims, [FlightPlan(i, p, cfg.seed * 100_003 + i) for i, p in enumerate(points)]


def predicted_poles(design: LoadedDesign, airframe: Airframe) -> np.ndarray:
    """The six slowest closed-loop poles of ``K`` on ``airframe`` as the campaign flies it
    (rad/s), sorted by imaginary then real part.

    The flown plant of :mod:`mavquad.plant`: ``b = l / I``, the airframe's actuator lag, the
    vehicle's 250 Hz zero-order hold (lockstep, no delay), and the rotor's gyroscopic coupling
    as the simulated vehicle has it (the physical cross product: ``A[1, 3] = -Jr Omega_r /
    Ixx``, ``A[3, 1] = +Jr Omega_r / Iyy``).
    """
    h = airframe.jr_kg_m2 * airframe.omega_r_rad_s
    q = (-h / airframe.ixx_kg_m2, h / airframe.iyy_kg_m2)
    plant = FlownPlant(airframe.actuator_tau_s, DEFAULT_RATE_HZ, 0)
    poles = closed_loop_poles(np.asarray(design.k, dtype=float), airframe.b(), plant, q=q)[0]
    poles = poles[np.argsort(-poles.real)][:6]
    return poles[np.lexsort((poles.real, poles.imag))]


def airframe_toml(airframe: Airframe) -> str:
    rows = ["[airframe]"]
    for name, value in asdict(airframe).items():
        rows.append(f"{name} = {json.dumps(value)}")
    return "\n".join(rows) + "\n"
