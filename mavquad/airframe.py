"""Airframe constants (Table I of the paper), validation and TOML loading.

The paper's equation (5) prints ``b_i = I / I_ii``; the ``I`` there is the arm length
``l`` of Table I (the standard model the paper follows, Bouabdallah 2004, drives each
axis with the torque ``l * u`` of a differential thrust ``u`` in newtons). So the
default input gains are ``b_i = l / I_ii`` in 1/(kg m). The literal reading
``b_i = 1 / I_ii`` is available as ``convention="unit_arm"`` for comparison only.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from .errors import AirframeError

__all__ = ["Airframe", "BConvention", "load_airframe", "airframe_from_mapping",
           "shipped_airframes"]

BConvention = Literal["arm_over_inertia", "unit_arm"]

#: Table I of the paper (source: the paper, Table I; values after [4]).
_TABLE_I: dict[str, float | str] = {
    "name": "paper-table-1",
    "ixx_kg_m2": 6.12233e-5,
    "iyy_kg_m2": 6.12233e-5,
    "izz_kg_m2": 8.11858e-5,
    "mass_kg": 0.5,
    "arm_m": 0.235,
    "omega_r_rad_s": 0.125,
    "jr_kg_m2": 6e-5,
}


@dataclass(frozen=True)
class Airframe:
    """Rigid-body constants of a quadrotor, SI units in every field name.

    Parameters
    ----------
    ixx_kg_m2, iyy_kg_m2, izz_kg_m2 : float
        Principal moments of inertia about the body x (roll), y (pitch) and z (yaw)
        axes, kg m^2. Finite and positive.
    mass_kg : float
        Vehicle mass, kg. Finite and positive.
    arm_m : float
        Distance from the centre of mass to a rotor, m (``l`` of Table I). Finite, positive.
    omega_r_rad_s : float
        Overall residual propeller angular speed, rad/s (``Omega_r``). Finite.
    jr_kg_m2 : float
        Rotor moment of inertia, kg m^2 (``J_r``). Finite and >= 0.
    max_torque_roll_nm, max_torque_pitch_nm, max_torque_yaw_nm : float
        Torque authority per axis, N m: the saturation of the simulated vehicle and the
        scale of normalized torque (1.0 = this torque). The paper gives none; the defaults
        (0.05, 0.05, 0.02) are those of a micro quadrotor with Table I's inertias
        (Crazyflie-class, 6e-5 kg m^2), an assumption to replace with the vehicle's own.
    angular_drag_nm_s : float
        First-order angular damper, N m per rad/s: the torque ``-drag * omega`` on each
        axis (PX4 SIH's ``SIH_KDW``; default 0, none). Only a stack design (``mavquad design
        --stack px4``) models it.
    actuator_tau_s : float
        First-order lag of the torque actuators, s (0 = none). Default 0.02 s, a typical
        small-motor time constant (assumption; the paper neglects actuator dynamics).
    name : str
        Free label carried into design documents.

    Examples
    --------
    >>> af = Airframe.paper()
    >>> [round(float(b), 1) for b in af.b()]
    [3838.4, 3838.4, 2894.6]
    """

    ixx_kg_m2: float
    iyy_kg_m2: float
    izz_kg_m2: float
    mass_kg: float
    arm_m: float
    omega_r_rad_s: float
    jr_kg_m2: float
    max_torque_roll_nm: float = 0.05
    max_torque_pitch_nm: float = 0.05
    max_torque_yaw_nm: float = 0.02
    actuator_tau_s: float = 0.02
    name: str = "airframe"
    angular_drag_nm_s: float = 0.0

    def __post_init__(self) -> None:
        positive = ("ixx_kg_m2", "iyy_kg_m2", "izz_kg_m2", "mass_kg", "arm_m",
                    "max_torque_roll_nm", "max_torque_pitch_nm", "max_torque_yaw_nm")
        for f in fields(self):
            if f.name == "name":
                if not isinstance(self.name, str):
                    raise AirframeError(f"airframe name must be a string, got {self.name!r}")
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise AirframeError(f"airframe {f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise AirframeError(f"airframe {f.name} must be finite, got {value!r}")
            if f.name in positive and value <= 0:
                raise AirframeError(f"airframe {f.name} must be positive, got {value!r}")
            if f.name in ("jr_kg_m2", "actuator_tau_s", "angular_drag_nm_s") and value < 0:
                raise AirframeError(f"airframe {f.name} must be >= 0, got {value!r}")

    @classmethod
    def paper(cls) -> Airframe:
        """Return the airframe of Table I of the paper."""
        return airframe_from_mapping(_TABLE_I)

    def b(self, convention: BConvention = "arm_over_inertia") -> NDArray[np.float64]:
        """Input gains ``(b1, b2, b3)`` of equation (5), 1/(kg m).

        Parameters
        ----------
        convention : {"arm_over_inertia", "unit_arm"}
            ``b_i = l / I_ii`` (default, torque = arm x differential thrust) or the
            literal print ``b_i = 1 / I_ii`` (u is then a torque in N m).

        Returns
        -------
        numpy.ndarray
            Shape (3,), roll, pitch, yaw.
        """
        inertia = np.array([self.ixx_kg_m2, self.iyy_kg_m2, self.izz_kg_m2])
        if convention == "arm_over_inertia":
            return self.arm_m / inertia
        if convention == "unit_arm":
            return 1.0 / inertia
        raise AirframeError(
            f"unknown b convention {convention!r}; use 'arm_over_inertia' or 'unit_arm'")

    def a_constants(self) -> dict[str, float]:
        """The constants ``a1..a5`` of equation (5), dimensionless or 1/s per unit."""
        ixx, iyy, izz, jr = self.ixx_kg_m2, self.iyy_kg_m2, self.izz_kg_m2, self.jr_kg_m2
        return {
            "a1": (iyy - izz) / ixx,
            "a2": jr / ixx,
            "a3": (izz - ixx) / iyy,
            "a4": jr / iyy,
            "a5": (ixx - iyy) / izz,
        }

    @property
    def max_torque_nm(self) -> tuple[float, float, float]:
        """Torque authority (roll, pitch, yaw), N m."""
        return (self.max_torque_roll_nm, self.max_torque_pitch_nm, self.max_torque_yaw_nm)

    def drag_1_s(self, axis: int) -> float:
        """The angular damper over the axis' inertia, 1/s (0 roll, 1 pitch, 2 yaw)."""
        inertia = (self.ixx_kg_m2, self.iyy_kg_m2, self.izz_kg_m2)[axis]
        return self.angular_drag_nm_s / inertia

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping of every field, for design documents (``angular_drag_nm_s`` only
        where it is not 0, so documents of airframes without it stay as they were)."""
        d = asdict(self)
        if not self.angular_drag_nm_s:
            del d["angular_drag_nm_s"]
        return d


def airframe_from_mapping(data: dict[str, Any], *, source: str = "airframe") -> Airframe:
    """Build an :class:`Airframe` from a mapping, naming missing or unknown keys.

    Parameters
    ----------
    data : dict
        Keys are the field names of :class:`Airframe` (SI units in the names).
    source : str
        Where the mapping came from, used in error messages.
    """
    known = {f.name for f in fields(Airframe)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise AirframeError(
            f"{source}: unknown airframe key {unknown[0]!r}; known keys: {', '.join(sorted(known))}"
        )
    required = [f.name for f in fields(Airframe)
                if f.name != "name" and f.default is dataclasses.MISSING]
    missing = [k for k in required if k not in data]
    if missing:
        raise AirframeError(f"{source}: missing airframe key {missing[0]!r}")
    try:
        return Airframe(**data)
    except AirframeError as exc:
        raise AirframeError(f"{source}: {exc}") from None


#: The airframe files shipped with mavquad (``mavquad/data/*.toml``).
_DATA = Path(__file__).resolve().parent / "data"


def shipped_airframes() -> tuple[str, ...]:
    """Names of the airframes shipped with mavquad, which ``load_airframe`` (and every
    ``--airframe``) takes in place of a path: ``px4-sih-quad``, PX4 SIH's own quad."""
    return tuple(sorted(f.stem for f in _DATA.glob("*.toml")))


def load_airframe(path: str | Path) -> Airframe:
    """Load an airframe from a TOML file, or a shipped one by name
    (:func:`shipped_airframes`).

    The file holds the fields of :class:`Airframe`, either at top level or under an
    ``[airframe]`` table. Keys absent from the file are an error (no silent defaults).

    Parameters
    ----------
    path : str or pathlib.Path
        The TOML file.

    Returns
    -------
    Airframe
        The validated constants (SI units: kg m^2, m, rad/s, N m, s).

    Raises
    ------
    AirframeError
        Unreadable, not TOML, a missing or invalid field (the message names it).
    """
    p = Path(path)
    if not p.exists() and str(path) in shipped_airframes():
        p = _DATA / f"{path}.toml"
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise AirframeError(f"{p}: cannot read airframe file: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise AirframeError(f"{p}: not valid TOML: {exc}") from None
    if "airframe" in data:
        if not isinstance(data["airframe"], dict):
            raise AirframeError(f"{p}: [airframe] must be a table")
        data = data["airframe"]
    return airframe_from_mapping(data, source=str(p))
