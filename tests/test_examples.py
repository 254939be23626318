"""The numbered examples run as their docstrings say, and the app example is the app's server."""

from __future__ import annotations

import pathlib
import re
import subprocess
import sys

from tests._helpers import websocket_handshake

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def test_every_example_has_a_number_and_a_docstring() -> None:
    import ast

    files = sorted(EXAMPLES.glob("*.py"))
    assert files
    for path in files:
        assert re.fullmatch(r"\d\d_[a-z0-9_]+\.py", path.name), path.name
        assert ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))), path.name


def test_the_app_example_serves_with_the_origin_check() -> None:
    process = subprocess.Popen(
        [sys.executable, str(EXAMPLES / "02_app_custom_scene.py"), "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        assert process.stdout is not None
        found = None
        for line in process.stdout:  # viser's banner comes first
            if found := re.search(r"^open http://127\.0\.0\.1:(\d+)", line):
                break
        assert found, process.stderr.read() if process.poll() is not None else "no URL"
        port = int(found.group(1))
        assert websocket_handshake(port, "http://evil.example")[0] == 403
        assert websocket_handshake(port, f"http://127.0.0.1:{port}")[0] == 101
    finally:
        process.terminate()
        process.wait(timeout=30)
