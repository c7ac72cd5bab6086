"""Shared fixtures: the default design is computed once per test session."""

from __future__ import annotations

import numpy as np
import pytest

from mavquad.airframe import Airframe
from mavquad.design import DesignResult, run_design
from mavquad.retention import DesignSpec


@pytest.fixture(scope="session")
def paper_airframe() -> Airframe:
    return Airframe.paper()


@pytest.fixture(scope="session")
def default_design(paper_airframe: Airframe) -> DesignResult:
    """The paper's-plant design (`mavquad design --plant ideal`, 100k sampled members)."""
    return run_design(DesignSpec(paper_airframe))


@pytest.fixture(scope="session")
def flown_design(paper_airframe: Airframe) -> DesignResult:
    """The design `mavquad design` makes with no options: the flown plant (20k members)."""
    from mavquad.design import default_spec

    return run_design(default_spec(paper_airframe), samples=20_000)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def design_json(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """The default design written to a design.json file, made once per run: pytest-xdist's
    workers share one file (the first to ask computes it, under a lock, the others wait)."""
    import fcntl
    import json
    import os

    from mavquad.design import design_to_dict

    root = tmp_path_factory.getbasetemp()
    if hasattr(request.config, "workerinput"):  # an xdist worker: its parent is the run's
        root = root.parent
    path = root / "design.json"
    with open(root / "design.json.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not path.exists():
            doc = design_to_dict(request.getfixturevalue("default_design"))
            tmp = root / "design.json.tmp"
            tmp.write_text(json.dumps(doc))
            os.replace(tmp, path)
    return path


@pytest.fixture(scope="session")
def loaded_design(design_json):  # type: ignore[no-untyped-def]
    """The default design as read back from its design.json (a LoadedDesign)."""
    import json

    from mavquad.design import design_from_dict

    return design_from_dict(json.loads(design_json.read_text()))
