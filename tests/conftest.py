from __future__ import annotations

import json
import os
import pathlib
import random
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from scdm import demo_scene_path

ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = pathlib.Path(__file__).resolve().parent / "data"

# derandomize=False, said: the profile's parent is the one in force at import, and under a CI
# variable that is Hypothesis's own "ci" profile (derandomize=True), which fixed every test's
# examples in CI and left the printed seed with no effect on them.
settings.register_profile(
    "default",
    max_examples=60,
    deadline=None,
    derandomize=False,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile("default")


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    """Every run draws fresh examples from one seed: --hypothesis-seed, $HYPOTHESIS_SEED or random.

    Runs before the hypothesis plugin reads the option, so the seed printed in the header is
    the one every test uses; ``--hypothesis-seed=N`` (or HYPOTHESIS_SEED=N) replays a run.
    The seed is put in the environment too: pytest-xdist's workers, started after this,
    parse the command line again and take it from there.
    """
    if config.getoption("hypothesis_seed", None) is None:
        seed = os.environ.get("HYPOTHESIS_SEED") or str(random.SystemRandom().randrange(2**32))
        config.option.hypothesis_seed = seed
    os.environ["HYPOTHESIS_SEED"] = str(config.option.hypothesis_seed)


def pytest_sessionstart(session: pytest.Session) -> None:
    """Print the seed even in quiet runs (pytest hides report headers with -q)."""
    seed = session.config.getoption("hypothesis_seed", None)
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line(f"hypothesis seed: {seed} (replay with --hypothesis-seed={seed})")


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


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """Headless Chromium, one per test module (skips without it unless SCDM_REQUIRE_BROWSER=1).

    Imported here, not at the top, so that tests without a browser do not load the app.
    """
    from tests._helpers import launched_browser

    with launched_browser() as b:
        yield b
