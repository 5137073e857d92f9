"""Cheap shared fixtures: seeded generators and the paper scenario's dataset and fit."""

from __future__ import annotations

import numpy as np
import pytest

import casl


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def paper_data() -> casl.Dataset:
    return casl.paper_dataset(seed=0)


@pytest.fixture(scope="session")
def paper_fit(paper_data: casl.Dataset) -> casl.FitResult:
    return casl.fit(paper_data, casl.FitConfig())
