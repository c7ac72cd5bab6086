"""sitl_bridge: carries a mavquad design into MAVLink flight stacks (parameters, SITL, logs).

This package owns every byte that crosses a process boundary.
"""

from __future__ import annotations

__all__ = ["__version__"]

__version__ = "0.1.0"
