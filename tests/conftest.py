"""Cheap shared fixtures: seeded generators and the paper scenario's dataset and fit."""

from __future__ import annotations

import os

import hypothesis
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


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--screenshots",
        metavar="DIR",
        default=None,
        help="keep the UI tests' screenshots in DIR (default: $CASL_SCREENSHOTS, else "
        "each test's temporary folder)",
    )


# CI draws the same hypothesis examples on every run (``CI=true``), so a submission's result
# does not depend on a lucky draw; a local run keeps exploring new ones.
hypothesis.settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    hypothesis.settings.load_profile("ci")
