"""Bounds that guarantee cost (issue 22, item 5): every admitted scene checks and plans in budget.

The scenes are built as ``benchmarks/bench_cost.py`` builds them. A scene at
the loader's bounds (200 links, 1000 control points, 1000 obstacles or a
100,000-triangle mesh) is refused by the cost model of
:mod:`scdm.scene.bounds` before any heavy work, with a message naming the
field and the numbers; one that the cost model admits finishes. Speed and
memory are measured by the benchmark, not asserted here, except for wide
margins in the subprocess tests.
"""

from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks.bench_cost import far_scene, long_scene
from scdm import Scene
from scdm.cli.main import main as scdm_main
from scdm.scene import bounds
from scdm.scene.bundled import bundled_scene_path
from scdm.scene.headspec import parse_head_spec
from scdm.scp.solver import SlidingControlPoints

BUNDLED = sorted(p.stem for p in bundled_scene_path("first_reach").parent.glob("*.json"))
ROOT = pathlib.Path(__file__).resolve().parents[1]


def write(tmp_path: pathlib.Path, name: str, data: dict) -> str:
    file = tmp_path / f"{name}.json"
    file.write_text(json.dumps(data, separators=(",", ":")))
    return str(file)


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = scdm_main(args)
    return code, capsys.readouterr().err


@pytest.fixture(scope="module")
def largest(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """The largest scenes the loader admits: 999 spheres and a 100k mesh; 1000 spheres."""
    folder = tmp_path_factory.mktemp("cost")
    full = dict(n_links=bounds.MAX_N_LINKS, n_points=bounds.MAX_CONTROL_POINTS)
    return {
        "mesh": write(
            folder,
            "mesh",
            long_scene(
                **full,
                n_spheres=bounds.MAX_OBSTACLES - 1,
                mesh_triangles=bounds.MAX_MESH_TRIANGLES,
            ),
        ),
        "spheres": write(folder, "spheres", long_scene(**full, n_spheres=bounds.MAX_OBSTACLES)),
    }


@pytest.mark.parametrize("name", ["mesh", "spheres"])
def test_the_largest_admitted_scenes_load(largest: dict[str, str], name: str) -> None:
    scene = Scene.load(largest[name])
    assert scene.robot.n_links == bounds.MAX_N_LINKS
    assert len(scene.path) == bounds.MAX_CONTROL_POINTS


@pytest.mark.parametrize("name", ["mesh", "spheres"])
def test_checking_the_largest_scenes_is_refused_by_the_cost_model(
    largest: dict[str, str], name: str, capsys
) -> None:
    code, err = run_cli(["check", largest[name]], capsys)
    assert code == 2 and "Traceback" not in err, err
    assert "error: path: 200 links x 1000 control points = 200000 exceeds" in err
    assert "error: --head (default 0:end:10): " in err and "link positions exceeds" in err
    assert "error: obstacles: " in err and "x 1000 obstacles = " in err


@pytest.mark.parametrize("name", ["mesh", "spheres"])
def test_planning_the_largest_scenes_is_refused_by_the_cost_model(
    largest: dict[str, str], name: str, capsys
) -> None:
    code, err = run_cli(["plan", largest[name]], capsys)
    cap = bounds.MAX_PLAN_WORK // (bounds.MAX_N_LINKS + 1) ** 2
    assert code == 2 and "Traceback" not in err, err
    assert err.startswith("error: limits: ") and f"more than the {cap} allowed" in err


def test_a_coarser_head_step_is_admitted_when_only_the_heads_were_too_many(
    tmp_path, capsys
) -> None:
    """The messages say what to change; doing so is admitted (checked by the model only)."""
    data = long_scene(n_links=200, n_points=500, n_spheres=1000)
    scene = Scene.from_dict(data)
    scp = SlidingControlPoints.from_scene(scene)
    heads = parse_head_spec("0:end:200", path_length=scp.path_length, max_count=10**6)
    assert (
        bounds.check_cost_problems(n_links=200, n_points=500, n_obstacles=1000, n_heads=len(heads))
        == []
    )


def _child(args: list[str], timeout: float = 150.0) -> tuple[int, str, float]:
    """``python -m scdm ARGS`` in a child with 3 GB of address space: status, stderr, peak MB."""
    code = (
        "import resource, subprocess, sys\n"
        "def cap(): resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))\n"
        f"p = subprocess.run([sys.executable, '-m', 'scdm', *{args!r}], preexec_fn=cap,\n"
        f"    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, timeout={timeout})\n"
        "sys.stderr.write(p.stderr)\n"
        "peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024\n"
        "print(p.returncode, peak)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    status, peak = out.stdout.split()
    return int(status), out.stderr, float(peak)


@pytest.mark.wallclock
@pytest.mark.parametrize("command", ["check", "plan"])
def test_a_control_point_a_kilometre_off_checks_and_plans_in_budget(tmp_path, command: str) -> None:
    """first_reach with a point at x = 990 m (issue 22: a MemoryError at 5.5 GB): it finishes
    (wide margin on memory: 2 GB; the benchmark measures 0.5-0.9 GB)."""
    # check's default --head 0:end:10 is 99,015 head lengths x 12 links, over MAX_CHECK_LINKS
    # (refused at once, test_checking_far_at_the_default_head_step_is_refused); every 20 mm is not.
    extra = ["--head", "0:end:20"] if command == "check" else []
    status, err, peak = _child([command, write(tmp_path, "far", far_scene()), *extra])
    assert status in (0, 1) and "Traceback" not in err, err
    assert peak < 2048.0


def test_checking_far_at_the_default_head_step_is_refused(tmp_path, capsys) -> None:
    code, err = run_cli(["check", write(tmp_path, "far", far_scene())], capsys)
    assert code == 2 and "Traceback" not in err, err
    assert err.startswith("error: --head (default 0:end:10): ") and "exceeds the 1000000" in err


# ------------------------------------------------------------------ the plan's own size


def _edge_plan_scene() -> dict:
    """bench_cost's ``edge``: 200 links x 500 points, 1000 spheres, about 1,200 samples."""
    return long_scene(n_links=bounds.MAX_N_LINKS, n_points=500, n_spheres=1000, samples=1_200.0)


def test_planning_the_edge_scene_is_refused_before_its_path_model(tmp_path, capsys) -> None:
    """Its path model would be 32,770 grid nodes x 201 joint points (and 3.8 million samples,
    23 GB, before the grid bound): refused at once, naming the path and the numbers."""
    code, err = run_cli(["plan", write(tmp_path, "edge", _edge_plan_scene())], capsys)
    assert code == 2 and "Traceback" not in err, err
    assert err.startswith("error: path: a motion over ")
    assert "x 201 joint points = " in err and f"more than the {bounds.MAX_PLAN_GRID_POINTS}" in err
    assert "--from and --to" in err


@pytest.mark.wallclock
def test_the_largest_admitted_plan_grid_is_refused_by_its_samples_in_budget(tmp_path) -> None:
    """The edge scene up to L_H = 55 m: its grid (about 18,000 nodes x 201) is admitted; its
    body's kinks slow the motion to over a million samples, refused before they are sampled
    (the benchmark measures about 11 s and 0.9 GB)."""
    file = write(tmp_path, "edge", _edge_plan_scene())
    status, err, peak = _child(["plan", file, "--to", "55000"])
    cap = bounds.plan_sample_cap(bounds.MAX_N_LINKS)
    assert status == 2 and "Traceback" not in err, err
    assert err.startswith("error: limits: the motion that holds every limit of the body (200")
    assert f"more than the {cap} allowed" in err
    assert peak < 2048.0


@pytest.mark.wallclock
def test_a_long_robot_on_a_long_path_plans_in_budget(tmp_path) -> None:
    """100 links on 250 points (a grid of 16,354 x 101): it plans (the benchmark: 11-16 s and
    0.5 GB; 0.76 GB before the path model was chunked)."""
    data = long_scene(n_links=100, n_points=250, n_spheres=500, samples=1_200.0)
    status, err, peak = _child(["plan", write(tmp_path, "long", data)])
    assert status in (0, 1) and "Traceback" not in err, err
    assert peak < 2048.0


def test_the_plan_grid_bound_is_exact_and_located() -> None:
    n = 200
    most = bounds.MAX_PLAN_GRID_POINTS // (n + 1)
    assert bounds.plan_grid_problems(most, n_links=n, length=1e4) == []
    (problem,) = bounds.plan_grid_problems(most + 1, n_links=n, length=1e4)
    assert problem.field == ("path",) and f"at most {most} head lengths" in problem.message
    # Staggered cable holes: N^2 crossings per pose.
    most = bounds.MAX_PLAN_STAGGER_WORK // (n + 1) ** 2
    assert bounds.plan_grid_problems(most, n_links=n, length=1e4, staggered=True) == []
    (problem,) = bounds.plan_grid_problems(most + 1, n_links=n, length=1e4, staggered=True)
    assert "staggered cable holes" in problem.message


def test_the_planned_samples_bound_is_exact_and_located() -> None:
    for staggered in (False, True):
        cap = bounds.plan_sample_cap(50, staggered=staggered)
        assert cap >= 1
        assert not bounds.planned_samples_problems(
            cap, n_links=50, duration=cap * 0.02, staggered=staggered
        )
        (problem,) = bounds.planned_samples_problems(
            cap + 0.5, n_links=50, duration=(cap + 0.5) * 0.02, staggered=staggered
        )
        assert problem.field == ("limits",) and f"more than the {cap} allowed" in problem.message
    assert bounds.plan_sample_cap(50, staggered=True) <= bounds.plan_sample_cap(50)
    (problem,) = bounds.planned_samples_problems(math.inf, n_links=5, duration=math.inf)
    assert "infinitely many samples" in problem.message


@settings(max_examples=60, deadline=None)
@given(
    nodes=st.integers(2, 10**6),
    n_links=st.integers(2, 200),
    more_nodes=st.integers(0, 10**6),
    more_links=st.integers(0, 100),
    staggered=st.booleans(),
)
def test_the_plan_grid_cost_model_is_monotone(
    nodes: int, n_links: int, more_nodes: int, more_links: int, staggered: bool
) -> None:
    if bounds.plan_grid_problems(nodes, n_links=n_links, length=1.0, staggered=staggered):
        assert bounds.plan_grid_problems(
            nodes + more_nodes,
            n_links=min(200, n_links + more_links),
            length=1.0,
            staggered=staggered,
        )


# ------------------------------------------------------------------ the cost model


@settings(max_examples=60, deadline=None)
@given(
    n_links=st.integers(2, 200),
    n_points=st.integers(2, 1000),
    n_obstacles=st.integers(0, 1000),
    n_heads=st.integers(1, 100_000),
    which=st.sampled_from(["n_links", "n_points", "n_obstacles", "n_heads"]),
    more=st.integers(1, 1000),
)
def test_the_check_cost_model_is_monotone_in_each_size(
    n_links: int, n_points: int, n_obstacles: int, n_heads: int, which: str, more: int
) -> None:
    """Growing any one size never turns a refusal into an admission, nor drops a problem."""
    small = dict(n_links=n_links, n_points=n_points, n_obstacles=n_obstacles, n_heads=n_heads)
    big = small | {which: small[which] + more}
    before = {p.field for p in bounds.check_cost_problems(**small)}
    after = {p.field for p in bounds.check_cost_problems(**big)}
    assert before <= after


@settings(max_examples=60, deadline=None)
@given(
    cores=st.integers(1, 3000),
    triangles=st.integers(0, 100_000),
    which=st.sampled_from([0, 1]),
    more=st.integers(1, 10_000),
)
def test_the_region_mesh_cost_model_is_monotone(
    cores: int, triangles: int, which: int, more: int
) -> None:
    grown = (cores + more, triangles) if which == 0 else (cores, triangles + more)
    if bounds.region_mesh_problems(cores, triangles):
        assert bounds.region_mesh_problems(*grown)


@settings(max_examples=60, deadline=None)
@given(
    length=st.floats(1.0, 1e6),
    n_links=st.integers(2, 200),
    more_length=st.floats(0.0, 1e6),
    more_links=st.integers(0, 100),
)
def test_the_plan_cost_model_is_monotone(
    length: float, n_links: int, more_length: float, more_links: int
) -> None:
    limits = dict(v_max=50.0, a_max=500.0, period=0.02)
    if bounds.plan_size_problems(length, n_links=n_links, **limits):
        assert bounds.plan_size_problems(
            length + more_length, n_links=min(200, n_links + more_links), **limits
        )


@pytest.mark.parametrize("name", BUNDLED)
def test_the_bundled_scenes_are_admitted(name: str) -> None:
    scene = Scene.load(bundled_scene_path(name))
    scp = SlidingControlPoints.from_scene(scene)
    heads = parse_head_spec(
        "0:end:10", path_length=scp.path_length, max_count=bounds.max_heads(scp.n_links)
    )
    assert not bounds.check_cost_problems(
        n_links=scp.n_links,
        n_points=len(scene.path),
        n_obstacles=len(scene.obstacles),
        n_heads=len(heads),
    )
    limits = scene.limits
    assert not bounds.plan_size_problems(
        scp.path_length,
        v_max=limits.v_max,
        a_max=limits.a_max,
        period=limits.period,
        n_links=scp.n_links,
    )


def test_a_realistic_large_scene_is_admitted() -> None:
    """50 links, 200 control points, 100 obstacles: checked at every 10 mm and planned."""
    scene = Scene.from_dict(long_scene(n_links=50, n_points=200, n_spheres=100))
    scp = SlidingControlPoints.from_scene(scene)
    heads = parse_head_spec("0:end:10", path_length=scp.path_length, max_count=10**6)
    assert not bounds.check_cost_problems(
        n_links=50, n_points=200, n_obstacles=100, n_heads=len(heads)
    )
    limits = scene.limits
    assert not bounds.plan_size_problems(
        scp.path_length,
        v_max=limits.v_max,
        a_max=limits.a_max,
        period=limits.period,
        n_links=50,
    )
