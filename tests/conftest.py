from __future__ import annotations

import json
import os
import pathlib

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from scdm import demo_scene_path

ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = pathlib.Path(__file__).resolve().parent / "data"

settings.register_profile(
    "default",
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
# CI replays the same examples on every run, so a result is reproducible; developers'
# runs keep exploring new ones.
settings.register_profile("ci", parent=settings.get_profile("default"), derandomize=True)
settings.load_profile("ci" if os.environ.get("CI") == "true" else "default")


@pytest.fixture(scope="session")
def reference() -> dict:
    return json.loads((DATA / "ccdhrm_reference_outputs.json").read_text())


@pytest.fixture(scope="session")
def demo_path() -> pathlib.Path:
    return demo_scene_path()


@pytest.fixture(scope="session")
def scenes_dir() -> pathlib.Path:
    return demo_scene_path().parent


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(7)
