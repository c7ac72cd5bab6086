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
    """The design `mavquad design` makes with no options (100k sampled members)."""
    return run_design(DesignSpec(paper_airframe))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
