"""Table I of the paper, run as ``python -m benchmarks.reproduction.table1``."""

from __future__ import annotations

import subprocess
import sys

from conftest import ROOT

from benchmarks.reproduction.table1 import main


def test_table1_on_two_small_scenes(capsys) -> None:
    code = main(["--scenes", "2", "--no-demo"])
    out = capsys.readouterr().out
    assert code == 0
    for method in ("| GS |", "| SEG |", "| SCP |", "| R-SCP |"):
        assert method in out
    assert "toppra" in out and "| rscp_motion_violations | 0 |" in out
    ratio = float(out.split("| rscp_ratio_max |")[1].split("|")[0])
    assert 1.0 <= ratio < 1.15


def test_table1_refuses_a_negative_scene_count(capsys) -> None:
    assert main(["--scenes", "-1"]) == 2
    assert "--scenes: must not be negative" in capsys.readouterr().err


def test_table1_runs_as_a_module_from_the_repository_root() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "benchmarks.reproduction.table1", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0 and "--no-toppra" in done.stdout
