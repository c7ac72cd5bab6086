"""The pole check of a real-stack log whose attitude setpoint moves: the setpoint is the
known input of the stack's cascade (:mod:`sitl_bridge.check.cascadefit`).

A PX4 ULog (``vehicle_attitude_setpoint``, high-rate logging) or an ArduPilot DataFlash log
(``ANG``/``ATT`` ``Des*``, fast attitude logging) records the setpoint its attitude
controller was given, at the controller's clock. Per axis the excited windows are found from
the setpoint itself (moves of at least :data:`MOVE_RAD` within :data:`MOVE_S`, grouped when
closer than :data:`GAP_S`, padded by :data:`PAD_S`, inside the flown segments); the window
with the most moves is fitted. The stack's loop model comes from the log's own parameters
(the filters and integral it flew), the prediction from the design's export with the same
filters: what a flight of the design on that stack should show.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mavquad.design import LoadedDesign

from ..check.cascadecheck import CascadeAxis, check_axes
from ..check.stackloops import FILTER_PARAMS, loop_models, stack_loops
from ..link.flavors import Flavor
from ..params.gains import k_to_params, params_to_k
from .convert import _reading, open_source

__all__ = ["setpoint_series", "excited_windows", "check_setpoint_log", "MOVE_RAD", "MOVE_S",
           "GAP_S", "PAD_S", "MIN_MOVES"]

MOVE_RAD = 0.02
MOVE_S = 0.1
GAP_S = 10.0
PAD_S = 3.0
#: Moves a window needs (a doublet is three).
MIN_MOVES = 3


def setpoint_series(path: Path) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """The logged attitude setpoint ``(t_s, [roll, pitch, yaw] rad)`` of a ULog or DataFlash
    log, or None (an MCAP, or no setpoint logged)."""
    with _reading(path):
        src = open_source(path)
        if src is None:
            return None
        sig = src.signals
    if sig.t_setpoint_s.size < 10:
        return None
    return np.asarray(sig.t_setpoint_s, dtype=float), np.asarray(sig.setpoint_rad, dtype=float)


def excited_windows(t_s: NDArray[np.float64], sp_rad: NDArray[np.float64],
                    flown_s: list[tuple[float, float]]) -> list[tuple[int, float, float]]:
    """Per axis the flown window with the most setpoint moves: ``(axis, start, end)`` s."""
    out = []
    sp = np.asarray(sp_rad, dtype=float).copy()
    sp[:, 2] = np.unwrap(sp[:, 2])
    for axis in range(3):
        best: tuple[int, float, float] | None = None
        for a, b in flown_s:
            keep = (t_s >= a) & (t_s <= b)
            t, v = t_s[keep], sp[keep, axis]
            if t.size < 10:
                continue
            before = np.interp(t - MOVE_S, t, v)
            moving = np.abs(v - before) > MOVE_RAD
            # one move per crossing into "moving"
            starts = t[np.flatnonzero(moving & ~np.concatenate([[False], moving[:-1]]))]
            if starts.size == 0:
                continue
            groups = np.split(starts, np.flatnonzero(np.diff(starts) > GAP_S) + 1)
            for g in groups:
                lo, hi = max(a, g[0] - 1.0), min(b, g[-1] + PAD_S)
                if g.size >= MIN_MOVES and (best is None or g.size > best[0]):
                    best = (int(g.size), float(lo), float(hi))
        if best is not None:
            out.append((axis, best[1], best[2]))
    return out


def check_setpoint_log(t_state_s: NDArray[np.float64], states: NDArray[np.float64],
                       t_sp_s: NDArray[np.float64], sp_rad: NDArray[np.float64],
                       windows: list[tuple[int, float, float]], design: LoadedDesign,
                       flavor: Flavor, params: Mapping[str, float],
                       design_params: Mapping[str, float] | None = None) -> list[CascadeAxis]:
    """Fit and decide each window; ``params`` are the log's (what flew), ``design_params``
    what was meant to be uploaded beyond the design's export (e.g. ``--param`` values)."""
    filters = {n: float(params[n]) for n in FILTER_PARAMS[flavor] if n in params}
    designed = {**k_to_params(design.k, design.airframe, flavor), **filters,
                **(design_params or {})}
    x = np.asarray(states, dtype=float)
    return check_axes(np.asarray(t_state_s, dtype=float), x[:, [0, 2, 4]], x[:, [1, 3, 5]],
                      t_sp_s, sp_rad, windows, design, loop_models(flavor, designed),
                      flown_models=loop_models(flavor, dict(params)),
                      flown_k=params_to_k({**designed, **params}, design.airframe, flavor),
                      stack_loops=stack_loops(flavor, {**designed, **params}))
