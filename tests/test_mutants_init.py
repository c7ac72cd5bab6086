"""Tests written against the mutants of ``mavquad/__init__.py`` and ``mavquad/errors.py``
(#17, ``make mutate MODULE=mavquad/__init__.py``): the lazy public names resolve to the very
objects their modules define (imported here by hand, name by name), an unknown name is the
standard one-line AttributeError, and every error class is both a MavquadError and the
standard exception the docstrings promise.
"""

from __future__ import annotations

import importlib
import subprocess
import sys
from types import ModuleType

import pytest

import mavquad.errors as errors  # the submodule itself, not through the lazy __getattr__


def _mavquad() -> ModuleType:
    """The package, imported inside each test: a module-level ``import mavquad`` would put it
    in this module's namespace, where pytest's doctest collector probes its attributes (a
    mutant of ``__getattr__`` then stops the collection instead of failing a test)."""
    return importlib.import_module("mavquad")


def test_each_public_name_is_the_object_its_module_defines() -> None:
    mavquad = _mavquad()
    from mavquad.airframe import Airframe, load_airframe
    from mavquad.api import Spread, audit_paper, load_design, make_design, save_design, spread_check
    from mavquad.audit import Claim
    from mavquad.design import DesignResult, LoadedDesign, SampledCheck
    from mavquad.errors import (
        AirframeError,
        DesignFileError,
        DesignInputError,
        InfeasibleDesign,
        MavquadError,
    )
    from mavquad.flown import PhysicalSet
    from mavquad.model import UncertaintySet
    from mavquad.plant import FlownPlant, closed_loop_poles
    from mavquad.retention import DesignSpec
    from mavquad.stacks import stack_limits
    from mavquad.stockloop import StackLoop, stack_loop

    by_hand = {
        "make_design": make_design, "save_design": save_design, "load_design": load_design,
        "audit_paper": audit_paper, "spread_check": spread_check, "Spread": Spread,
        "Airframe": Airframe, "load_airframe": load_airframe, "DesignSpec": DesignSpec,
        "DesignResult": DesignResult, "LoadedDesign": LoadedDesign,
        "SampledCheck": SampledCheck, "Claim": Claim, "FlownPlant": FlownPlant,
        "PhysicalSet": PhysicalSet, "UncertaintySet": UncertaintySet,
        "closed_loop_poles": closed_loop_poles, "MavquadError": MavquadError,
        "AirframeError": AirframeError, "DesignInputError": DesignInputError,
        "DesignFileError": DesignFileError, "InfeasibleDesign": InfeasibleDesign,
        "StackLoop": StackLoop, "stack_loop": stack_loop, "stack_limits": stack_limits,
    }
    assert sorted(by_hand) == sorted(n for n in mavquad.__all__ if n != "__version__")
    for name, obj in by_hand.items():
        assert getattr(mavquad, name) is obj, name
    assert mavquad.__version__ == "0.1.0"


@pytest.mark.parametrize("name", ["nope", "ShapeError", "_EXPORTS_"])
def test_an_unknown_name_is_the_standard_attribute_error(name: str) -> None:
    # ShapeError exists in mavquad.errors but is not exported
    mavquad = _mavquad()
    with pytest.raises(AttributeError, match=f"^module 'mavquad' has no attribute '{name}'$"):
        getattr(mavquad, name)


def test_import_mavquad_imports_no_design_module() -> None:
    code = ("import sys, mavquad; mavquad.FlownPlant; "
            "print(sorted(m for m in sys.modules if m.startswith('mavquad')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)
    loaded = eval(out.stdout)  # a printed list of module names
    assert "mavquad.plant" in loaded  # imported on first use
    assert "mavquad.api" not in loaded
    assert "mavquad.design" not in loaded


@pytest.mark.parametrize("cls", [errors.AirframeError, errors.ShapeError, errors.DesignInputError,
                                 errors.InfeasibleDesign, errors.StructureError,
                                 errors.DesignFileError])
def test_every_error_is_a_mavquad_error_and_a_value_error(cls: type[Exception]) -> None:
    assert issubclass(cls, errors.MavquadError)
    assert issubclass(cls, ValueError)
    with pytest.raises(ValueError, match="^one line$"):
        raise cls("one line")
    assert errors.MavquadError.__mro__[1] is Exception
    assert sorted(errors.__all__) == sorted(
        ["MavquadError", "AirframeError", "ShapeError", "DesignInputError", "InfeasibleDesign",
         "StructureError", "DesignFileError"])
