"""``scdm plan`` and ``scdm bench table1``: outputs and exit statuses."""

from __future__ import annotations

import json
import re

import numpy as np

from scdm import Scene, SlidingControlPoints
from scdm.cli.main import main


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_plan_json_holds_the_limits_and_exits_0(capsys, scenes_dir) -> None:
    scene = scenes_dir / "feeder_cavity.json"
    code, out, err = _run(capsys, "plan", str(scene), "--to", "400", "--json")
    data = json.loads(out)
    assert code == 0 and err == ""
    assert {"t", "head_lengths", "joints", "violations"} <= data.keys()
    assert data["violations"] == [] and data["head_lengths"][0] == 0.0
    assert data["head_lengths"][-1] == 400.0
    joints = np.array(data["joints"])
    steps = np.linalg.norm(np.diff(joints, axis=0), axis=-1) / 0.02
    assert steps.max() <= 50.0 * (1 + 1e-6)
    exact = SlidingControlPoints.from_scene(Scene.load(scene)).follow(
        np.array(data["head_lengths"])
    )
    np.testing.assert_array_equal(joints, exact)


def test_plan_takes_the_limits_from_the_command_line(capsys, scenes_dir) -> None:
    scene = str(scenes_dir / "feeder_cavity.json")
    code, out, _ = _run(
        capsys,
        "plan",
        scene,
        "--from",
        "100",
        "--to",
        "300",
        "--v-max",
        "20",
        "--a-max",
        "100",
        "--period",
        "0.01",
        "--json",
    )
    data = json.loads(out)
    assert code == 0
    np.testing.assert_allclose(np.diff(data["t"]), 0.01)
    steps = np.linalg.norm(np.diff(np.array(data["joints"]), axis=0), axis=-1) / 0.01
    assert steps.max() <= 20.0 * (1 + 1e-6)


def test_plan_exits_1_and_names_what_it_cannot_hold(capsys, demo_path) -> None:
    code, out, err = _run(capsys, "plan", str(demo_path), "--to", "500", "--json")
    data = json.loads(out)
    assert code == 1
    kinds = {v["kind"] for v in data["violations"]}
    assert "planning_angle" in kinds and "joint 11" in err
    assert all(not v["fixable"] for v in data["violations"])


def test_plan_csv(capsys, tmp_path, scenes_dir) -> None:
    out_file = tmp_path / "p.csv"
    code, out, _ = _run(
        capsys,
        "plan",
        str(scenes_dir / "feeder_cavity.json"),
        "--to",
        "120",
        "--csv",
        str(out_file),
    )
    assert code == 0 and "all hold" in out
    rows = out_file.read_text().splitlines()
    assert rows[0].startswith("t,head_length,") and float(rows[-1].split(",")[1]) == 120.0


def test_plan_unusable_input_exits_2(capsys, tmp_path, scenes_dir) -> None:
    scene = str(scenes_dir / "feeder_cavity.json")
    for argv in (
        ["plan", str(tmp_path / "missing.json")],
        ["plan", scene, "--to", "1e9"],
        ["plan", scene, "--v-max", "-3"],
    ):
        code, _, err = _run(capsys, *argv)
        assert code == 2 and err.startswith("error: ")


def test_plan_holds_the_actuators_of_the_scenes_cable_section(capsys, tmp_path, scenes_dir) -> None:
    """R-SCP holds the cable drives' limits too: with 2 mm/s cables it slows down (exit 0)."""
    data = json.loads((scenes_dir / "first_reach.json").read_text())
    assert main(["plan", str(scenes_dir / "first_reach.json")]) == 0
    fast = capsys.readouterr().out
    assert "actuators: all within their limits" in fast
    data["robot"]["cables"] = {"max_cable_speed": 2.0, "max_cable_acceleration": 20.0}
    slow = tmp_path / "slow.json"
    slow.write_text(json.dumps(data))
    assert main(["plan", str(slow)]) == 0
    out, _ = capsys.readouterr()
    assert "limits: all hold" in out
    assert "actuators: all within their limits" in out

    def seconds(text: str) -> float:
        found = re.search(r" in ([0-9.]+) s \(", text)
        assert found is not None, text
        return float(found.group(1))

    assert seconds(out) > seconds(fast)  # slowed down for the cables
