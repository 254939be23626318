"""``scdm check``: verdicts on the shipped scenes and the JSON report."""

from __future__ import annotations

import json

from scdm.cli.main import main


def _check(capsys, *argv: str) -> tuple[int, dict]:
    code = main(["check", *argv, "--json"])
    return code, json.loads(capsys.readouterr().out)


def test_the_demo_region_meets_six_spheres(capsys, demo_path):
    code, report = _check(capsys, str(demo_path), "--head", "0:end:50")
    assert code == 1 and not report["clear"]
    hit = {c["obstacle"] for c in report["region_collisions"]}
    assert hit == {f"obstacle[{i}]" for i in (3, 4, 23, 53, 59, 66)}
    deepest = max(report["region_collisions"], key=lambda c: c["depth"])
    # 57.81: the grown block's growth rounded up to 1e-4 L (holding.GROWTH_STEP), 57.79 unrounded.
    assert deepest["obstacle"] == "obstacle[23]" and abs(deepest["depth"] - 57.81) < 0.005
    assert report["body_collisions"] and report["min_clearance"] < 0
    # The region holds the solver's whole body, wound part and exit included.
    assert report["body_outside_region"] == []


def test_our_external_maintenance_scene_is_clear(capsys, scenes_dir):
    code, report = _check(capsys, str(scenes_dir / "external_maintenance.json"))
    assert code == 0 and report["clear"]
    assert report["region_collisions"] == [] and report["body_collisions"] == []
    assert report["min_clearance"] > 100


def test_unusable_input_exits_2(capsys, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert main(["check", str(bad)]) == 2
    assert "robot: is missing" in capsys.readouterr().err
