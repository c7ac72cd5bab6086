"""mavquad: robust quadrotor attitude control by pole retention (the design core).

Pure math: arrays and dataclasses in, arrays and dataclasses out. The bridge to MAVLink
flight stacks lives in :mod:`sitl_bridge`, which this package never imports.

The public API (everything in ``__all__``; modules not listed here are internal and may
change): :func:`make_design` makes a certified design with the defaults of ``mavquad design``,
:func:`save_design` / :func:`load_design` write and read ``design.json``, :func:`audit_paper`
recomputes the paper's claims, :func:`spread_check` re-checks a design by sampling. Names are
imported on first use, so ``import mavquad`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .version import __version__

#: public name -> the module that defines it
_EXPORTS = {
    "make_design": "api", "save_design": "api", "load_design": "api", "audit_paper": "api",
    "spread_check": "api", "Spread": "api",
    "Airframe": "airframe", "load_airframe": "airframe",
    "DesignSpec": "retention", "DesignResult": "design", "LoadedDesign": "design",
    "SampledCheck": "design", "Claim": "audit",
    "FlownPlant": "plant", "PhysicalSet": "flown", "UncertaintySet": "model",
    "closed_loop_poles": "plant", "StackLoop": "stockloop", "stack_loop": "stockloop",
    "stack_limits": "stacks",
    "MavquadError": "errors", "AirframeError": "errors", "DesignInputError": "errors",
    "DesignFileError": "errors", "InfeasibleDesign": "errors",
}

__all__ = [
    "__version__",
    "make_design",
    "save_design",
    "load_design",
    "audit_paper",
    "spread_check",
    "Spread",
    "Airframe",
    "load_airframe",
    "DesignSpec",
    "DesignResult",
    "LoadedDesign",
    "SampledCheck",
    "Claim",
    "FlownPlant",
    "PhysicalSet",
    "UncertaintySet",
    "closed_loop_poles",
    "StackLoop",
    "stack_loop",
    "stack_limits",
    "MavquadError",
    "AirframeError",
    "DesignInputError",
    "DesignFileError",
    "InfeasibleDesign",
]

if TYPE_CHECKING:
    from .airframe import Airframe, load_airframe
    from .api import Spread, audit_paper, load_design, make_design, save_design, spread_check
    from .audit import Claim
    from .design import DesignResult, LoadedDesign, SampledCheck
    from .errors import (
        AirframeError,
        DesignFileError,
        DesignInputError,
        InfeasibleDesign,
        MavquadError,
    )
    from .flown import PhysicalSet
    from .model import UncertaintySet
    from .plant import FlownPlant, closed_loop_poles
    from .retention import DesignSpec
    from .stacks import stack_limits
    from .stockloop import StackLoop, stack_loop


def __getattr__(name: str) -> Any:
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'mavquad' has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{mod}"), name)
