"""Shared fixtures: each design is computed once per test run, also across xdist workers (and
across the two runs of ``make unit``, which share :data:`SHARED_ENV`)."""

from __future__ import annotations

import fcntl
import os
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mavquad.airframe import Airframe
from mavquad.design import DesignResult, run_design
from mavquad.retention import DesignSpec

#: A directory shared by the pytest runs of one ``make unit`` (its parallel and its serial
#: part): a design computed by the first run is read by the second instead of computed again.
#: Unset, each run computes its own.
SHARED_ENV = "MAVQUAD_TEST_SHARED"


def _run_root(request: pytest.FixtureRequest, factory: pytest.TempPathFactory) -> Path:
    shared = os.environ.get(SHARED_ENV)
    if shared:
        root = Path(shared)
        root.mkdir(parents=True, exist_ok=True)
        return root
    root = factory.getbasetemp()
    if hasattr(request.config, "workerinput"):  # an xdist worker: its parent is the run's
        root = root.parent
    return root


def _once_per_run(request: pytest.FixtureRequest, factory: pytest.TempPathFactory, name: str,
                  make: Callable[[], Any]) -> Any:
    """``make()`` computed by the first worker that asks (under a lock), read by the others."""
    root = _run_root(request, factory)
    path = root / f"{name}.pickle"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not path.exists():
            value = make()
            tmp = root / f"{name}.tmp"
            tmp.write_bytes(pickle.dumps(value))
            os.replace(tmp, path)
            return value
    return pickle.loads(path.read_bytes())


@pytest.fixture(scope="session")
def once_per_run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
                 ) -> Callable[[str, Callable[[], Any]], Any]:
    """``once_per_run(name, make)``: ``make()`` computed once per test run, also across xdist
    workers (for fixtures that run a command or compute a design; the value is pickled)."""
    return lambda name, make: _once_per_run(request, tmp_path_factory, name, make)


@pytest.fixture(scope="session")
def paper_airframe() -> Airframe:
    return Airframe.paper()


@pytest.fixture(scope="session")
def default_design(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory,
                   paper_airframe: Airframe) -> DesignResult:
    """The paper's-plant design (`mavquad design --plant ideal`, 100k sampled members)."""
    return _once_per_run(request, tmp_path_factory, "default_design",
                         lambda: run_design(DesignSpec(paper_airframe)))


@pytest.fixture(scope="session")
def flown_design(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory,
                 paper_airframe: Airframe) -> DesignResult:
    """`mavquad design --stack px4 --loop lumped` (20k sampled members): the flown plant
    with the defaults, gains kept within PX4's documented ranges, so that its exported
    parameters pass the upload's range guard (the tests upload it to PX4-flavoured
    vehicles and fly it; a design for PX4's own loop would be refused there)."""
    from mavquad.design import default_spec
    from mavquad.stacks import STACK_LIMITS

    return _once_per_run(request, tmp_path_factory, "flown_design",
                         lambda: run_design(default_spec(paper_airframe,
                                                         limits=STACK_LIMITS["px4"]),
                                            samples=20_000))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def _write_design(factory: pytest.TempPathFactory, result: DesignResult, name: str) -> Path:
    import json

    from mavquad.design import design_to_dict

    path = factory.mktemp(name) / "design.json"
    path.write_text(json.dumps(design_to_dict(result)))
    return path


@pytest.fixture(scope="session")
def design_json(tmp_path_factory: pytest.TempPathFactory, flown_design: DesignResult) -> Path:
    """The default design (`mavquad design`: the flown plant) as a design.json file."""
    return _write_design(tmp_path_factory, flown_design, "design")


@pytest.fixture(scope="session")
def ideal_design_json(tmp_path_factory: pytest.TempPathFactory,
                      default_design: DesignResult) -> Path:
    """The paper's-plant design (`mavquad design --plant ideal`) as a design.json file."""
    return _write_design(tmp_path_factory, default_design, "ideal")


@pytest.fixture(scope="session")
def loaded_design(design_json):  # type: ignore[no-untyped-def]
    """The default (flown-plant) design as read back from its design.json (a LoadedDesign)."""
    import json

    from mavquad.design import design_from_dict

    return design_from_dict(json.loads(design_json.read_text()))
