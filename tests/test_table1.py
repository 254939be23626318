"""Table I of the paper, run as ``python -m benchmarks.reproduction.table1``."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT
from hypothesis import given
from hypothesis import strategies as st

from benchmarks.reproduction.metrics import FollowingMetrics, Stat
from benchmarks.reproduction.table1 import (
    COLUMNS,
    METHODS,
    SceneResult,
    aggregate,
    generated_scenes,
    main,
    run_scene,
)


def test_table1_on_two_small_scenes(capsys) -> None:
    code = main(["--scenes", "2", "--no-demo"])
    out = capsys.readouterr().out
    assert code == 0
    for method in ("| GS |", "| SEG |", "| SCP |", "| R-SCP optimal |", "| R-SCP paper |"):
        assert method in out
    assert "Max.: the worst scene's mean" in out and "not a bound" in out
    assert "toppra" in out and "| rscp_motion_violations | 0 |" in out
    ratio = float(out.split("| rscp_ratio_max |")[1].split("|")[0])
    assert 1.0 <= ratio < 1.15


def test_table1_refuses_a_negative_scene_count(capsys) -> None:
    assert main(["--scenes", "-1"]) == 2
    assert "--scenes: must not be negative" in capsys.readouterr().err
    assert main(["--gs-iterations", "0"]) == 2
    assert "--gs-iterations: must be at least 1" in capsys.readouterr().err
    assert main(["--toppra-spacing", "-1"]) == 2
    assert "--toppra-spacing: must be positive" in capsys.readouterr().err


def test_table1_runs_as_a_module_from_the_repository_root() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "benchmarks.reproduction.table1", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0 and "--no-toppra" in done.stdout


@st.composite
def _results(draw):
    """Scene results with random cycles, per-scene means and run times for every method."""
    count = draw(st.integers(1, 5))
    value = st.floats(0.0, 100.0)
    out = []
    for k in range(count):
        metrics, seconds = {}, {}
        for method in METHODS:
            cycles = draw(st.integers(1, 3000))

            def stat(v=value):
                mean = draw(v)
                return Stat(mean, mean + draw(v))

            metrics[method] = FollowingMetrics(
                cycles=cycles,
                time_ms=None,
                path_error=stat(),
                element_error_max=draw(value),
                tip_error=stat(),
                velocity=stat(),
                angle=stat(),
                collision_rate=draw(st.floats(0.0, 1.0)),
                collision_cycles=0,
            )
            seconds[method] = draw(st.floats(1e-6, 10.0))
        out.append(SceneResult(f"s{k}", metrics, seconds, None, None, None))  # type: ignore[arg-type]
    return out


@given(_results())
def test_every_column_of_every_row_is_pooled_the_same_way(results) -> None:
    for method in METHODS:
        agg = aggregate(results, method)
        ms = [r.metrics[method] for r in results]
        cycles = np.array([m.cycles for m in ms], float)
        scene_means = {
            "time_ms": np.array([r.seconds[method] for r in results]) / cycles * 1e3,
            "path_error": np.array([m.path_error.mean for m in ms]),
            "tip_error": np.array([m.tip_error.mean for m in ms]),
            "velocity": np.array([m.velocity.mean for m in ms]),
            "angle": np.array([m.angle.mean for m in ms]),
            "collision_pct": np.array([m.collision_rate for m in ms]) * 100.0,
        }
        assert set(agg) == set(COLUMNS) == set(scene_means)
        for column, means in scene_means.items():
            # Avg.: over all cycles of all scenes; Max.: the worst scene's mean.
            assert agg[column].mean == pytest.approx(np.average(means, weights=cycles))
            assert agg[column].max == pytest.approx(means.max())


def test_every_row_is_timed_as_its_whole_run_per_cycle() -> None:
    scene = generated_scenes(1, seed=3)[0]
    result = run_scene(scene, with_toppra=False, gs_iterations=2)
    assert set(result.metrics) == set(METHODS) == set(result.seconds)
    assert result.metrics["R-SCP optimal"].cycles == result.trajectory.n_samples
    assert result.metrics["R-SCP paper"].cycles == result.paper.n_samples
    for method, m in result.metrics.items():
        per_cycle = result.seconds[method] / m.cycles * 1e3
        assert m.time_ms is not None and result.seconds[method] > 0.0
        assert (m.time_ms.mean, m.time_ms.max) == pytest.approx((per_cycle, per_cycle))
    # The GS row is GS with the budget asked for: its head is free and misses the path.
    assert result.metrics["GS"].tip_error.max > 1e-6 > result.metrics["SEG"].tip_error.max
