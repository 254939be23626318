from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = pathlib.Path(__file__).resolve().parent / "data"

settings.register_profile(
    "default",
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile("default")


@pytest.fixture(scope="session")
def reference() -> dict:
    return json.loads((DATA / "ccdhrm_reference_outputs.json").read_text())


@pytest.fixture(scope="session")
def demo_path() -> pathlib.Path:
    return ROOT / "assets" / "scenes" / "ccdhrm_demo.json"


@pytest.fixture(scope="session")
def scenes_dir() -> pathlib.Path:
    return ROOT / "assets" / "scenes"


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(7)
