"""The plant that flies: actuator lag, sampled control with zero-order hold, transport delay.

The paper designs for (7)-(8): three double integrators driven directly by ``u``. What flies
(our simulated vehicle, a real autopilot) adds, per axis, a first-order actuator lag
``a' = (u - a) / tau`` between the command and the differential thrust, and a controller that
samples the state every ``T = 1 / rate_hz`` seconds and holds its command until the next
sample (zero-order hold), possibly ``d`` periods late. The state of the flown plant is
``[x (6, the paper's order), a_roll, a_pitch, a_yaw]`` (rad, rad/s, N); ``K`` (3x6) still
acts on the first six only: the lag states are not fed back.

Two views of the same plant:

* **exact** (:func:`closed_loop_poles`): the sampled closed loop ``Phi - Gamma K`` (with the
  delay line when ``d > 0``), its eigenvalues ``z`` mapped back by ``s = log(z) / T``;
* **continuous equivalent** (:func:`equivalent_coefficients`): the hold and the delay folded
  into the lag, ``tau_eq = tau + T / 2 + d T``. Its characteristic polynomial is monic and
  multiaffine in ``(k, b_i, lambda_i = 1 / tau_eq_i, q)``, which is what the certificate's
  mapping theorem needs. With the defaults (20 ms, 250 Hz) it places the retained poles within
  about 1e-3 rad/s of the exact ones (measured: ``tests/test_plant.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import DesignInputError
from .model import UNCERTAINTY_POSITIONS, UncertaintyModel

__all__ = [
    "FlownPlant",
    "DEFAULT_RATE_HZ",
    "flown_matrices",
    "closed_loop_poles",
    "equivalent_coefficients",
    "axis_polynomial_affine",
]

#: Control rate of the bridge's vehicle and streamer (``SIM_CTRL_HZ``), Hz.
DEFAULT_RATE_HZ = 250.0


@dataclass(frozen=True)
class FlownPlant:
    """Dynamics between ``u = -K x`` and the rigid body that the paper's model leaves out.

    Parameters
    ----------
    lag_s : float
        First-order actuator lag per axis, s (0: none).
    rate_hz : float
        Controller sample rate with zero-order hold, Hz (0: continuous control).
    delay_periods : int
        Transport delay between the state sample and the command taking effect, in control
        periods (0 for the bridge's lockstep loop, where the command computed from a sample
        is applied from that sample's instant).
    """

    lag_s: float = 0.02
    rate_hz: float = DEFAULT_RATE_HZ
    delay_periods: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lag_s) and self.lag_s >= 0):
            raise DesignInputError(f"actuator lag must be finite and >= 0 s, got {self.lag_s}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz >= 0):
            raise DesignInputError(f"control rate must be finite and >= 0 Hz, got "
                                   f"{self.rate_hz}")
        if isinstance(self.delay_periods, bool) or not isinstance(self.delay_periods, int) \
                or self.delay_periods < 0:
            raise DesignInputError(f"delay must be a whole number of periods >= 0, got "
                                   f"{self.delay_periods!r}")
        if self.delay_periods and not self.rate_hz:
            raise DesignInputError("a delay in control periods needs a control rate")

    @classmethod
    def ideal(cls) -> FlownPlant:
        """The paper's plant (7)-(8): no lag, continuous control."""
        return cls(0.0, 0.0, 0)

    @property
    def is_ideal(self) -> bool:
        """True for the paper's plant."""
        return self.lag_s == 0 and self.rate_hz == 0

    @property
    def period_s(self) -> float:
        """Control period, s (0 for continuous control)."""
        return 1.0 / self.rate_hz if self.rate_hz else 0.0

    def equivalent_lag_s(self, lag_s: float | None = None) -> float:
        """Lag of the continuous equivalent, ``tau + T / 2 + d T``, s."""
        tau = self.lag_s if lag_s is None else lag_s
        return tau + self.period_s * (0.5 + self.delay_periods) if self.rate_hz else tau

    def to_dict(self) -> dict[str, Any]:
        """Mapping for design documents."""
        return {"lag_s": self.lag_s, "rate_hz": self.rate_hz,
                "delay_periods": self.delay_periods,
                "equivalent_lag_s": self.equivalent_lag_s()}


def _batch(value: ArrayLike, shape: tuple[int, ...], name: str) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=float)
    if arr.shape == shape:
        arr = arr[None]
    if arr.shape[1:] != shape or not np.all(np.isfinite(arr)):
        raise DesignInputError(f"{name} must be finite with shape {shape} or (n, *{shape}), "
                               f"got {arr.shape}")
    return arr


def flown_matrices(b: ArrayLike, lag_s: ArrayLike, q: ArrayLike | None = None,
                   model: UncertaintyModel = "gyro"
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Continuous (A, B) of the rigid body with actuator lag, batched.

    Parameters
    ----------
    b : array_like, shape (3,) or (n, 3)
        Input gains l / I per axis, 1/(kg m).
    lag_s : float or array_like, shape (n,) or (n, 3)
        Actuator lag, s; one per member or per member and axis. All zero gives the 6-state
        plant (7)-(8).
    q : array_like, shape (2,) or (n, 2), optional
        Gyroscopic couplings entering A(q) at ``model``'s positions, 1/s.
    model : {"gyro", "paper"}
        Where q enters.

    Returns
    -------
    (A, B) : numpy.ndarray
        Shapes (n, 9, 9) and (n, 9, 3) (or (n, 6, 6), (n, 6, 3) without lag).
    """
    bb = _batch(b, (3,), "b")
    n = bb.shape[0]
    lag = np.broadcast_to(np.asarray(lag_s, dtype=float).reshape(-1, 1) if np.ndim(lag_s) <= 1
                          else np.asarray(lag_s, dtype=float), (n, 3)) if np.size(lag_s) > 0 \
        else np.zeros((n, 3))
    qq = np.zeros((n, 2)) if q is None else np.broadcast_to(_batch(q, (2,), "q"), (n, 2))
    has_lag = bool(np.any(lag > 0))
    if has_lag and not np.all(lag > 0):
        raise DesignInputError("either every actuator lag is positive or all are zero")
    size = 9 if has_lag else 6
    a = np.zeros((n, size, size))
    bm = np.zeros((n, size, 3))
    for i in range(3):
        a[:, 2 * i, 2 * i + 1] = 1.0
        if has_lag:
            a[:, 2 * i + 1, 6 + i] = bb[:, i]
            a[:, 6 + i, 6 + i] = -1.0 / lag[:, i]
            bm[:, 6 + i, i] = 1.0 / lag[:, i]
        else:
            bm[:, 2 * i + 1, i] = bb[:, i]
    for j, (r, c) in enumerate(UNCERTAINTY_POSITIONS[model]):
        a[:, r, c] += qq[:, j]
    return a, bm


def _zoh(a: NDArray[np.float64], bm: NDArray[np.float64], t_s: float
         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    from scipy.linalg import expm

    from ._blas import one_blas_thread

    n, s, m = bm.shape
    aug = np.zeros((n, s + m, s + m))
    aug[:, :s, :s] = a * t_s
    aug[:, :s, s:] = bm * t_s
    with one_blas_thread():  # one small product per member: threads only pass it around
        e = expm(aug)
    return e[:, :s, :s], e[:, :s, s:]


def closed_loop_poles(k: ArrayLike, b: ArrayLike, plant: FlownPlant, *,
                      lag_s: ArrayLike | None = None, q: ArrayLike | None = None,
                      model: UncertaintyModel = "gyro") -> NDArray[np.complex128]:
    """Exact closed-loop poles of ``u = -K x`` on the flown plant, rad/s, batched.

    Sampled control: the eigenvalues ``z`` of the sampled loop (with ``d`` delay states per
    input) mapped by ``s = log(z) / T`` (an eigenvalue at exactly ``z = 0`` maps to ``-inf``).
    The count is 6 (ideal) or 9 (with lag) per member, plus 3 per period of delay.

    Parameters
    ----------
    k : array_like, shape (3, 6) or (n, 3, 6)
        Gains, N per rad and N per rad/s.
    b : array_like, shape (3,) or (n, 3)
        l / I per axis, 1/(kg m).
    plant : FlownPlant
        Lag, rate and delay.
    lag_s : float or array_like, optional
        Overrides ``plant.lag_s`` (per member, or per member and axis), s.
    q : array_like, shape (2,) or (n, 2), optional
        Gyroscopic couplings, 1/s.
    model : {"gyro", "paper"}
        Where q enters A(q).

    Returns
    -------
    numpy.ndarray, shape (n, 6 or 9 (+ 3 d)), complex
        Sorted by real part then imaginary part in each row.

    Examples
    --------
    >>> import numpy as np
    >>> kk = np.zeros((3, 6)); kk[2, 4:] = 8 / 2894.6, 4 / 2894.6
    >>> kk[0, :2] = kk[1, 2:4] = 1e-3, 1e-3
    >>> p = closed_loop_poles(kk, [3838.4, 3838.4, 2894.6], FlownPlant.ideal())[0]
    >>> bool(np.min(np.abs(p - (-2 + 2j))) < 1e-9)
    True
    """
    kk = _batch(k, (3, 6), "K")
    bb = _batch(b, (3,), "b")
    n = max(kk.shape[0], bb.shape[0])
    kk = np.broadcast_to(kk, (n, 3, 6))
    bb = np.broadcast_to(bb, (n, 3))
    lag = plant.lag_s if lag_s is None else lag_s
    a, bm = flown_matrices(bb, lag if np.size(lag) else 0.0, q, model)
    size = a.shape[1]
    kfull = np.zeros((n, 3, size))
    kfull[:, :, :6] = kk
    if not plant.rate_hz:
        acl = a - bm @ kfull
        poles = np.linalg.eigvals(acl)
    else:
        t = plant.period_s
        phi, gam = _zoh(a, bm, t)
        d = plant.delay_periods
        if d == 0:
            z = np.linalg.eigvals(phi - gam @ kfull)
        else:
            dim = size + 3 * d
            big = np.zeros((n, dim, dim))
            big[:, :size, :size] = phi
            big[:, :size, size:size + 3] = gam  # the oldest queued command acts now
            for j in range(d - 1):
                big[:, size + 3 * j:size + 3 * j + 3, size + 3 * (j + 1):size + 3 * (j + 2)] = \
                    np.eye(3)
            big[:, dim - 3:, :size] = -kfull  # the newest command is computed from x_k
            z = np.linalg.eigvals(big)
        z = z.astype(complex)
        nonzero = z != 0
        poles = np.where(nonzero, np.log(np.where(nonzero, z, 1.0)) / t, -np.inf)
    out = np.asarray(poles, dtype=complex)
    idx = np.lexsort((out.imag, np.round(out.real, 9)), axis=-1)
    return np.take_along_axis(out, idx, axis=1)


def _polymul(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row-wise product of polynomial coefficient rows (descending powers)."""
    out = np.zeros((a.shape[0], a.shape[1] + b.shape[1] - 1))
    for i in range(a.shape[1]):
        out[:, i:i + b.shape[1]] += a[:, i:i + 1] * b
    return out


def _polyadd(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    w = max(a.shape[1], b.shape[1])
    pa = np.pad(a, ((0, 0), (w - a.shape[1], 0)))
    pb = np.pad(b, ((0, 0), (w - b.shape[1], 0)))
    return pa + pb


def equivalent_coefficients(k_angle: ArrayLike, k_rate: ArrayLike, b: ArrayLike,
                            lam: ArrayLike | None, q: ArrayLike | None = None,
                            model: UncertaintyModel = "gyro") -> NDArray[np.float64]:
    """Monic characteristic polynomial of the continuous equivalent, batched.

    Per axis ``P_i(s) = s^3 + lam_i s^2 + lam_i b_i k_rate_i s + lam_i b_i k_angle_i``
    (``lam = 1 / tau_eq``; without lag ``s^2 + b_i k_rate_i s + b_i k_angle_i``). With the
    ``gyro`` coupling the roll-pitch block gives ``P_r P_p - q1 q2 s^2 (s + lam_r)(s + lam_p)``
    (without lag ``- q1 q2 s^2``); the printed (24) is block triangular and q drops out. Every
    coefficient is multiaffine in (k, b, lam, q): each enters through one row of sI - A_cl.

    Parameters
    ----------
    k_angle, k_rate : array_like, shape (n, 3)
        Decoupled gains per axis (roll, pitch, yaw), N per rad and N per rad/s.
    b : array_like, shape (n, 3)
        l / I per axis, 1/(kg m).
    lam : array_like, shape (n, 3), or None
        Inverse equivalent lag per axis, 1/s; None for the lag-free plant.
    q : array_like, shape (n, 2), optional
        Gyroscopic couplings, 1/s.
    model : {"gyro", "paper"}
        Where q enters.

    Returns
    -------
    numpy.ndarray, shape (n, 10) (or (n, 7) without lag)
        Descending powers of s, leading 1.
    """
    ka = np.atleast_2d(np.asarray(k_angle, dtype=float))
    kr = np.atleast_2d(np.asarray(k_rate, dtype=float))
    bb = np.atleast_2d(np.asarray(b, dtype=float))
    n = max(ka.shape[0], kr.shape[0], bb.shape[0])
    ka, kr, bb = (np.broadcast_to(v, (n, 3)) for v in (ka, kr, bb))
    one = np.ones(n)
    zero = np.zeros(n)
    if lam is None:
        axes = [np.column_stack([one, bb[:, i] * kr[:, i], bb[:, i] * ka[:, i]])
                for i in range(3)]
    else:
        ll = np.broadcast_to(np.atleast_2d(np.asarray(lam, dtype=float)), (n, 3))
        axes = [np.column_stack([one, ll[:, i], ll[:, i] * bb[:, i] * kr[:, i],
                                 ll[:, i] * bb[:, i] * ka[:, i]]) for i in range(3)]
    rp = _polymul(axes[0], axes[1])
    if q is not None and model == "gyro":
        qq = np.broadcast_to(np.atleast_2d(np.asarray(q, dtype=float)), (n, 2))
        s2 = np.column_stack([one, zero, zero])
        cross = s2 * (qq[:, 0] * qq[:, 1])[:, None]
        if lam is not None:
            cross = _polymul(_polymul(cross, np.column_stack([one, ll[:, 0]])),
                             np.column_stack([one, ll[:, 1]]))
        rp = _polyadd(rp, -cross)
    return _polymul(rp, axes[2])


def axis_polynomial_affine(b_axis: float, plant: FlownPlant
                           ) -> tuple[NDArray[np.float64], NDArray[np.float64], str]:
    """One axis's characteristic polynomial as ``c0 + M @ (k_angle, k_rate)``.

    For continuous control the variable is s and the polynomial is the continuous-equivalent
    one (degree 2, or 3 with lag); for sampled control it is the exact z-domain polynomial of
    the sampled axis (degree 3 + d with lag). It is affine in the axis's two gains because the
    axis has one input.

    Returns
    -------
    (c0, M, variable) : numpy.ndarray, numpy.ndarray, str
        Shapes (deg + 1,) and (deg + 1, 2), descending powers; ``variable`` is "s" or "z".
    """
    lag = plant.lag_s
    if not plant.rate_hz:
        if lag == 0:
            return np.array([1.0, 0.0, 0.0]), np.array([[0, 0], [0, b_axis], [b_axis, 0]]), "s"
        lam = 1.0 / lag
        return (np.array([1.0, lam, 0.0, 0.0]),
                np.array([[0, 0], [0, 0], [0, lam * b_axis], [lam * b_axis, 0]]), "s")

    def charpoly(ka: float, kr: float) -> NDArray[np.float64]:
        bvec = np.array([b_axis, b_axis, b_axis])
        kk = np.zeros((3, 6))
        kk[0, :2] = ka, kr
        a, bm = flown_matrices(bvec, lag, None)
        # keep the roll axis alone: rows/cols of phi, phi_dot and a_roll
        sel = [0, 1, 6] if a.shape[1] == 9 else [0, 1]
        a1 = a[:, sel][:, :, sel]
        b1 = bm[:, sel][:, :, :1]
        phi, gam = _zoh(a1, b1, plant.period_s)
        kf = np.zeros((1, 1, len(sel)))
        kf[0, 0, :2] = ka, kr
        d = plant.delay_periods
        size = len(sel)
        dim = size + d
        big = np.zeros((dim, dim))
        if d == 0:
            big = phi[0] - gam[0] @ kf[0]
        else:
            big[:size, :size] = phi[0]
            big[:size, size] = gam[0][:, 0]
            for j in range(d - 1):
                big[size + j, size + j + 1] = 1.0
            big[dim - 1, :size] = -kf[0, 0]
        return np.real(np.poly(big))

    unit = 1.0 / b_axis  # gains of order 1 / b keep the sampled matrix well scaled
    c0 = charpoly(0.0, 0.0)
    m = np.column_stack([charpoly(unit, 0.0) - c0, charpoly(0.0, unit) - c0]) / unit
    return c0, m, "z"
