"""The simulated quadrotor (kept as an import path): its parts live in :mod:`sitl_bridge.sim`."""

from __future__ import annotations

from .sim import (
    DEFAULT_INTERVALS_S,
    MAV_CMD_NEW_FLIGHT,
    MAV_CMD_RESET_STATE,
    Stats,
    Vehicle,
    VehicleConfig,
)

__all__ = ["VehicleConfig", "Vehicle", "Stats", "MAV_CMD_RESET_STATE", "MAV_CMD_NEW_FLIGHT",
           "DEFAULT_INTERVALS_S"]
