"""mavquad: robust quadrotor attitude control by pole retention (the design core).

Pure math: arrays and dataclasses in, arrays and dataclasses out. The bridge to MAVLink
flight stacks lives in :mod:`sitl_bridge`, which this package never imports.
"""

from __future__ import annotations

__all__ = ["__version__"]

__version__ = "0.1.0"
