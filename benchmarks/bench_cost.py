"""Cost of the largest scenes the loader admits: ``scdm check`` and ``scdm plan``, time and memory.

Run ``python -m benchmarks.bench_cost [NAME ...]`` (default: every scene). It
writes each scene below to a temporary folder and runs ``python -m scdm check
FILE`` and ``python -m scdm plan FILE``, each in its own child process with
its address space capped at 3 GB (``RLIMIT_AS``) and a 120 s timeout, and
prints per scene and command the exit status, the wall time, the peak
resident memory (``ru_maxrss`` of the child) and the last line of stderr.
The target (issue 22, item 5) is that every admitted scene loads, checks and
plans within 60 s and 2 GB, or is refused at once with a located message
(exit 2, no traceback).

Scenes (:func:`scenes`), all at the bounds of :mod:`scdm.scene.bounds`:

- ``mesh``: 200 links, 1000 control points, 999 spheres and one mesh of
  100,000 triangles (the whole scene's mesh budget) along the path;
- ``spheres``: the same robot and path with 1000 spheres and no mesh;
- ``far``: the bundled ``first_reach`` with its last control point's x at
  990,000 mm (just inside the +-1e6 mm coordinate bound);
- ``realistic``: 50 links, 200 control points, 100 spheres (must stay admitted);
- ``edge`` and ``edge_mesh``: the largest scenes the cost model of
  :mod:`scdm.scene.bounds` admits for ``check`` (200 links x 500 points with
  1000 spheres, checked at 495 head lengths; 100 links x 1000 points with 999
  spheres and a mesh of 4,000 triangles), which must finish within the
  target; ``edge``'s plan (at least 1,200 samples) is refused at once: its
  path model would be 32,770 grid nodes x 201 joint points, over
  ``MAX_PLAN_GRID_POINTS``;
- ``edge_plan``: ``edge`` planned up to L_H = 55 m (``--to 55000``), the
  largest grid the plan bound admits for 200 links: the body's kinks slow it
  to over a million samples, refused before they are sampled;
- ``long``: 100 links x 250 points with 500 spheres, planned in full (a grid
  of 16,354 x 101 joint points);
- ``demo``: the authors' demo scene (``ccdhrm_demo``), as a reference.
"""

from __future__ import annotations

import json
import math
import pathlib
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

import numpy as np

from scdm.scene.bounds import MAX_CONTROL_POINTS, MAX_MESH_TRIANGLES, MAX_N_LINKS, MAX_OBSTACLES
from scdm.scene.bundled import bundled_scene_path

MEMORY_CAP = 3 * 1024**3
"""Address-space cap of each child (bytes): past it the child gets a MemoryError."""
TIMEOUT = 120.0
"""Wall time after which a child is killed (s)."""
BUDGET_SECONDS = 60.0
"""The target: wall time of one command on a scene the loader admits (s)."""
BUDGET_MB = 2048.0
"""The target: peak resident memory of one command (MB)."""


def _bundled(name: str) -> dict:
    return json.loads(bundled_scene_path(name).read_text())


def long_scene(
    *,
    n_links: int,
    n_points: int,
    n_spheres: int,
    mesh_triangles: int = 0,
    samples: float = 19_000.0,
    seed: int = 0,
) -> dict:
    """A robot of ``n_links`` links fed along a line, on a gently winding path of ``n_points``.

    Links are 100 mm long and 20 mm thick, fed by a straight ``points`` base
    (as ``feeder_cavity``'s); the path turns by at most 6 deg per control
    point, 198 mm apart: with 1000 points it is as long as ``scdm check``'s
    default ``--head 0:end:10`` admits for 200 links (19,900 head lengths).
    The scene's v_max is raised so that ``scdm plan`` is admitted too (about
    19,000 samples; the plan bound is 19,900 for 200 links).
    """
    rng = np.random.default_rng(seed)
    link = 100.0
    step = 198.0
    feed = np.array([[-link * (n_links - i), 0.0, 1000.0] for i in range(n_links + 1)])
    robot = {
        "n_links": n_links,
        "link_length": link,
        "link_diameter": 20.0,
        "joint_limit_deg": 30.0,
        "base": {"type": "points", "points": feed.tolist()},
    }
    points = [feed[-1]]
    heading, pitch = 0.0, 0.0
    for _ in range(n_points - 1):
        d = np.array(
            [
                math.cos(pitch) * math.cos(heading),
                math.cos(pitch) * math.sin(heading),
                math.sin(pitch),
            ]
        )
        points.append(points[-1] + step * d)
        heading += math.radians(rng.uniform(-6.0, 6.0))
        pitch = float(np.clip(pitch + math.radians(rng.uniform(-3.0, 3.0)), -0.3, 0.3))
    path = np.array(points)
    obstacles: list[dict] = []
    diameter = robot["link_diameter"]
    for i in range(n_spheres):
        at = path[1 + (i * (len(path) - 2)) // max(n_spheres, 1)]
        offset = rng.normal(size=3)
        offset *= (diameter * rng.uniform(1.2, 4.0)) / np.linalg.norm(offset)
        obstacles.append(
            {
                "type": "sphere",
                "name": f"s{i}",
                "center": np.round(at + offset, 3).tolist(),
                "radius": round(float(rng.uniform(2.0, 10.0)), 3),
            }
        )
    if mesh_triangles:
        obstacles.append(_sheet(path, mesh_triangles, below=3.0 * diameter))
    return {
        "about": f"bench_cost: {n_links} links, {n_points} control points, "
        f"{n_spheres} spheres, {mesh_triangles} mesh triangles",
        "robot": robot,
        "path": np.round(path, 4).tolist(),
        "obstacles": obstacles,
        "limits": _fast_limits(step * (n_points - 1), 0.02, samples),
    }


def _fast_limits(length: float, period: float, samples: float = 19_000.0) -> dict:
    """Limits under which a rest-to-rest plan over ``length`` mm takes about ``samples``."""
    v_max = max(50.0, round(length / (samples * period), 1))
    return {"v_max": v_max, "a_max": max(500.0, 20.0 * v_max), "period": period}


def _sheet(path: np.ndarray, triangles: int, *, below: float) -> dict:
    """A flat triangulated sheet of at most ``triangles`` triangles under the path's extent."""
    n = int(math.sqrt(triangles / 2.0)) + 1  # (n - 1)^2 quads, two triangles each
    low, high = path.min(axis=0), path.max(axis=0)
    xs = np.linspace(low[0] - 100.0, high[0] + 100.0, n)
    ys = np.linspace(low[1] - 100.0, high[1] + 100.0, n)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    z = np.full_like(gx, low[2] - below)
    vertices = np.stack([gx, gy, z], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).reshape(-1)
    b, c, d = a + n, a + 1, a + n + 1
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([c, b, d], 1)])
    faces = faces[:triangles]
    return {
        "type": "mesh",
        "name": "sheet",
        "vertices": np.round(vertices, 1).tolist(),
        "faces": faces.tolist(),
    }


def far_scene(coordinate: float = 990_000.0) -> dict:
    """``first_reach`` with its last control point's x at ``coordinate`` mm.

    Its v_max is raised so that ``scdm plan`` is admitted (with 50 mm/s the
    990 m motion needs 990,000 samples and is refused at once).
    """
    data = _bundled("first_reach")
    data["path"][-1][0] = coordinate
    data["limits"] = _fast_limits(coordinate, data["limits"]["period"])
    return data


def scenes() -> dict[
    str, tuple[Callable[[], dict], list[str]] | tuple[Callable[[], dict], list[str], list[str]]
]:
    """The benchmark's scenes by name (built on demand), with extra ``check`` (and ``plan``)
    arguments."""
    return {
        "mesh": (
            lambda: long_scene(
                n_links=MAX_N_LINKS,
                n_points=MAX_CONTROL_POINTS,
                n_spheres=MAX_OBSTACLES - 1,
                mesh_triangles=MAX_MESH_TRIANGLES,
            ),
            [],
        ),
        "spheres": (
            lambda: long_scene(
                n_links=MAX_N_LINKS, n_points=MAX_CONTROL_POINTS, n_spheres=MAX_OBSTACLES
            ),
            [],
        ),
        # The default --head 0:end:10 is 99,015 x 12 link positions, over MAX_CHECK_LINKS.
        "far": (far_scene, ["--head", "0:end:20"]),
        "realistic": (lambda: long_scene(n_links=50, n_points=200, n_spheres=100), []),
        # The largest the cost model admits: 200 links x 500 points (MAX_SWEEP), 1000
        # spheres at 495 head lengths (MAX_CHECK_PAIRS); its plan's grid is over
        # MAX_PLAN_GRID_POINTS.
        "edge": (_edge, ["--head", "0:end:200"]),
        # The largest plan grid admitted for 200 links (about 18,000 nodes x 201).
        "edge_plan": (_edge, ["--head", "0:end:200"], ["--to", "55000"]),
        "long": (
            lambda: long_scene(n_links=100, n_points=250, n_spheres=500, samples=1_200.0),
            ["--head", "0:end:50"],
        ),
        # 100 links x 1000 points (MAX_SWEEP) with one mesh of 4,000 triangles.
        "edge_mesh": (
            lambda: long_scene(
                n_links=100,
                n_points=MAX_CONTROL_POINTS,
                n_spheres=MAX_OBSTACLES - 1,
                mesh_triangles=4_000,
                samples=4_800.0,
            ),
            ["--head", "0:end:200"],
        ),
        "demo": (lambda: _bundled("ccdhrm_demo"), []),
    }


def _edge() -> dict:
    return long_scene(n_links=MAX_N_LINKS, n_points=500, n_spheres=MAX_OBSTACLES, samples=1_200.0)


def write_scene(data: dict, path: pathlib.Path) -> pathlib.Path:
    path.write_text(json.dumps(data, separators=(",", ":")))
    return path


def _cap_memory() -> None:  # runs in the child before exec
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP, MEMORY_CAP))


def run_command(
    args: list[str], *, timeout: float = TIMEOUT, cap: bool = True
) -> dict[str, object]:
    """Run ``python -m scdm ARGS`` in a child; its status, wall time, peak RSS and stderr.

    Peak RSS is ``ru_maxrss`` of RUSAGE_CHILDREN (kB on Linux): the largest child
    this process has waited for, so call it from a fresh process (:func:`measure` does).
    """
    started = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "scdm", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        preexec_fn=_cap_memory if cap else None,
    )
    try:
        _, err = proc.communicate(timeout=timeout)
        timed_out = False
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        timed_out = True
    elapsed = time.perf_counter() - started
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    text = err.decode("utf-8", "replace")
    lines = [line for line in text.splitlines() if line.strip()]
    return {
        "status": "timeout" if timed_out else proc.returncode,
        "seconds": elapsed,
        "peak_mb": peak_kb / 1024.0,
        "traceback": "Traceback" in text,
        "last": lines[-1] if lines else "",
    }


def measure(
    name: str,
    build: Callable[[], dict],
    check_args: list[str],
    folder: pathlib.Path,
    plan_args: list[str] | None = None,
) -> list[dict]:
    """Check and plan one scene, each in a fresh child process (run via a wrapper so that
    ``ru_maxrss`` is that command's alone)."""
    file = write_scene(build(), folder / f"{name}.json")
    rows = []
    for command in ("check", "plan"):
        extra = check_args if command == "check" else plan_args or []
        row = _isolated([command, str(file), *extra])
        row |= {"scene": name, "command": command, "bytes": file.stat().st_size}
        rows.append(row)
        _print_row(row)
    return rows


def _isolated(args: list[str]) -> dict:
    """:func:`run_command` in a fresh interpreter, so that RUSAGE_CHILDREN is this run's."""
    code = (
        "import json, sys; from benchmarks.bench_cost import run_command; "
        f"print(json.dumps(run_command({args!r})))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=pathlib.Path(__file__).resolve().parents[1],
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _print_row(row: dict) -> None:
    ok = (
        row["status"] in (0, 1, 2)
        and not row["traceback"]
        and row["seconds"] <= BUDGET_SECONDS
        and row["peak_mb"] <= BUDGET_MB
    )
    print(
        f"{row['scene']:10s} {row['command']:5s} exit {row['status']!s:7s} "
        f"{row['seconds']:7.1f} s {row['peak_mb']:8.0f} MB  "
        f"{'ok  ' if ok else 'OVER'} {'TRACEBACK ' if row['traceback'] else ''}"
        f"{str(row['last'])[:150]}",
        flush=True,
    )


def main(names: list[str]) -> None:
    table = scenes()
    chosen = names or list(table)
    print(
        f"each command in a child with RLIMIT_AS {MEMORY_CAP / 1024**3:g} GB, "
        f"timeout {TIMEOUT:g} s; target {BUDGET_SECONDS:g} s and {BUDGET_MB:g} MB"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for name in chosen:
            build, check_args, *plan_args = table[name]
            measure(name, build, check_args, pathlib.Path(tmp), *plan_args)


if __name__ == "__main__":
    main(sys.argv[1:])
