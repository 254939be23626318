"""The scdm command line: follow, info, exit statuses and head specifications."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from scdm import ScdmError
from scdm.cli.main import main
from scdm.scene import parse_head_spec


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_follow_json_has_the_documented_fields(capsys, demo_path):
    code, out, _ = _run(capsys, "follow", str(demo_path), "--head", "0,100,250.5", "--json")
    data = json.loads(out)
    assert code == 0
    assert data["head_lengths"] == [0.0, 100.0, 250.5]
    assert np.array(data["joints"]).shape == (3, 13, 3)
    assert data["ok"] == [True, True, True]
    assert isinstance(data["messages"], list)
    assert np.allclose(data["joints"][0][-1], [-209.10185069, -92.0, 921.24773992])


def test_follow_raw_matches_the_reference(capsys, demo_path, reference):
    code, out, _ = _run(capsys, "follow", str(demo_path), "--head", "0:2350:25", "--json", "--raw")
    data = json.loads(out)
    ref = {e["head_length"]: e["joints"] for e in reference["scp"] if e["ok"]}
    for h, joints in zip(data["head_lengths"], data["joints"], strict=True):
        assert np.abs(np.array(joints) - np.array(ref[h])).max() < 1.0
    assert code == 0


def test_wound_joints_are_on_the_drum_in_the_default_output(capsys, demo_path):
    _, out, _ = _run(capsys, "follow", str(demo_path), "--head", "0:600:37.5", "--json")
    data = json.loads(out)
    center = np.array([0.0, -92, 557])
    for joints in data["joints"]:
        radial = np.linalg.norm((np.array(joints[:6]) - center)[:, [0, 2]], axis=1)
        assert np.allclose(radial[:3], 420.0)
    assert np.all(np.diff(data["drum_rotation_deg"]) > 0)


def test_exit_status_1_when_a_length_cannot_be_answered(capsys, demo_path):
    code, out, _ = _run(capsys, "follow", str(demo_path), "--head", "0,5000", "--json")
    data = json.loads(out)
    assert code == 1 and data["ok"] == [True, False] and data["joints"][1] is None
    assert any("outside the path" in m for m in data["messages"])


def test_exit_status_2_for_unusable_input(capsys, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"robot": {}, "path": []}')
    code, _, err = _run(capsys, "follow", str(bad), "--head", "0")
    assert code == 2 and "robot.n_links" in err and "Traceback" not in err
    code, _, err = _run(capsys, "follow", str(bad), "--head", "a:b")
    assert code == 2


def test_info_reports_the_scene(capsys, demo_path):
    code, out, _ = _run(capsys, "info", str(demo_path))
    assert code == 0
    assert "13 control points, length 2399.506 mm" in out
    assert "windows" in out and "80" in out


def test_the_console_script_runs_as_a_module(demo_path):
    done = subprocess.run(
        [sys.executable, "-m", "scdm", "follow", str(demo_path), "--head", "0", "--json"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0 and json.loads(done.stdout)["ok"] == [True]


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("0,100,250.5", [0, 100, 250.5]),
        ("0:100:25", [0, 25, 50, 75, 100]),
        ("0:90:25", [0, 25, 50, 75]),
        ("5", [5]),
        ("0:end:500", [0, 500, 1000]),
    ],
)
def test_head_specs(spec, expected):
    assert np.allclose(parse_head_spec(spec, path_length=1000.0), expected)


@pytest.mark.parametrize("spec", ["", "a", "0:1", "0:10:0", "1:0:-1", "nan", "0:1e6:1e-6"])
def test_bad_head_specs_are_refused(spec):
    with pytest.raises(ScdmError):
        parse_head_spec(spec)
