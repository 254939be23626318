"""Hostile input: every bad scene, flag, upload or port name gets a located error, never a crash.

Covers issue 13 items 2, 3, 4b, 5 and 5b on the library and command-line
side: files that are not regular (``/dev/zero``, a FIFO), non-UTF-8 bytes,
deep nesting, huge numbers, lone surrogates, counts past the documented
bounds, plan limits that would need unbounded samples, mesh files named by
an uploaded scene, and pyserial URLs as port names.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import trimesh
from hypothesis import given
from hypothesis import strategies as st

from scdm import InputError, Scene, SceneError, plan
from scdm.cli.main import main as scdm_main
from scdm.hardware import ControllerError, SerialController, port_problems
from scdm.scene import bounds
from scdm.scene.bundled import bundled_scene_path

DEMO = (
    pathlib.Path(__file__).resolve().parents[1] / "scdm" / "scene" / "scenes" / "ccdhrm_demo.json"
)


def demo_data() -> dict:
    return json.loads(DEMO.read_text())


def refused(text: str, **kwargs: object) -> list[str]:
    with pytest.raises(SceneError) as info:
        Scene.from_json(text, **kwargs)  # type: ignore[arg-type]
    return [str(p) for p in info.value.problems]


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = scdm_main(args)
    return code, capsys.readouterr().err


# ---------------------------------------------------------------------- files and bytes


def test_dev_zero_and_a_fifo_are_refused_at_once(tmp_path, capsys) -> None:
    fifo = tmp_path / "scene.json"
    os.mkfifo(fifo)
    for path in ("/dev/zero", str(fifo)):
        code, err = run_cli(["check", path], capsys)
        assert code == 2 and "is not a regular file" in err, err


def test_a_file_over_the_size_limit_is_refused_unread(tmp_path, capsys) -> None:
    big = tmp_path / "big.json"
    with big.open("wb") as f:
        f.truncate(bounds.MAX_SCENE_BYTES + 1)  # sparse: nothing to read
    code, err = run_cli(["check", str(big)], capsys)
    assert code == 2 and f"at most {bounds.MAX_SCENE_BYTES} bytes" in err


def test_non_utf8_bytes_are_located(tmp_path, capsys) -> None:
    raw = DEMO.read_bytes()
    bad = tmp_path / "bad.json"
    bad.write_bytes(raw[:200] + b"\xff" + raw[200:])
    code, err = run_cli(["check", str(bad)], capsys)
    assert code == 2 and "byte 200" in err and "Traceback" not in err


def test_deep_nesting_is_refused_before_parsing() -> None:
    for text in ("[" * 1000 + "]" * 1000, '{"a":' * 5000 + "1" + "}" * 5000):
        (message,) = refused(text)
        assert "deep" in message and str(bounds.MAX_NESTING) in message
    data = demo_data()
    data["extra"] = [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[0]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]
    with pytest.raises(SceneError, match="nests deeper"):
        Scene.from_dict(data)


def _nesting_by_hand(text: str) -> tuple[int, bool]:
    """JSON text's nesting depth by a plain state machine (strings and escapes skipped),
    and whether a string is left open at the end."""
    depth = deepest = 0
    inside = escaped = False
    for ch in text:
        if inside:
            escaped, inside = (False, True) if escaped else (ch == "\\", ch != '"')
        elif ch == '"':
            inside = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest, inside


@given(
    st.lists(
        st.sampled_from(["[", "]", "{", "}", '"', "\\", "a", ",", '"[{', '\\"', "\\\\"]),
        max_size=40,
    ).map("".join)
)
def test_json_nesting_skips_strings_and_escapes(text: str) -> None:
    deepest, open_string = _nesting_by_hand(text)
    if not open_string:  # as in any JSON the parser accepts
        assert bounds.json_nesting(text) == deepest


def test_a_4_mb_name_costs_no_memory_to_skip() -> None:
    """Measured in a fresh process: the peak resident size the nesting check adds."""
    code = (
        "import resource; from scdm.scene.bounds import json_nesting\n"
        "q, b = chr(34), chr(92)\n"
        "text = '{' + q + 'o' + q + ': [{' + q + 'name' + q + ': ' + q + 'a' * 4_000_000"
        " + b + q + 'x' + q + '}]}'\n"
        "before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "assert json_nesting(text) == 3\n"
        "print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) // 1024)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert int(done.stdout) < 50, f"{done.stdout.strip()} MB"  # the former pattern: 460 MB


@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [
        (("robot", "link_length"), 10**400, "robot.link_length: must be within"),
        (("robot", "link_diameter"), 1e308, "robot.link_diameter: must be within"),
        (
            ("robot", "n_links"),
            10**6,
            f"robot.n_links: must be an integer from 2 to {bounds.MAX_N_LINKS}",
        ),
        (("limits", "v_max"), 1e-9, "limits.v_max: must be from"),
        (("limits", "a_max"), 5e-324, "limits.a_max: must be from"),
        (("limits", "period"), 1e308, "limits.period: must be from"),
        (("path", 2, 0), 1e308, "path[2][0]: must be within"),
    ],
)
def test_extreme_numbers_are_located(field: tuple, value: object, expected: str) -> None:
    data = demo_data()
    target = data
    for key in field[:-1]:
        target = target[key]
    target[field[-1]] = value
    with pytest.raises(SceneError) as info:
        Scene.from_dict(data)
    assert any(str(p).startswith(expected) for p in info.value.problems), info.value.problems


def test_a_scene_too_slow_to_plan_loads_but_its_plan_is_refused() -> None:
    # A scene is a path and a robot; only the plan of its whole path needs too many samples.
    data = demo_data()
    data["limits"]["v_max"] = 1e-3
    scene = Scene.from_dict(data)
    with pytest.raises(InputError) as info:
        plan(scene)
    assert any(str(p).startswith("limits: a motion over") for p in info.value.problems)


def test_a_huge_integer_beyond_pythons_digit_limit_is_located() -> None:
    text = DEMO.read_text().replace('"n_links": 12', '"n_links": ' + "9" * 5000, 1)
    (message,) = refused(text)
    assert "not usable JSON" in message and len(message) < 200


def test_bad_values_are_quoted_as_short_excerpts() -> None:
    data = demo_data()
    data["robot"]["n_links"] = [0] * 1_000_000
    data["obstacles"][0]["name"] = ["x" * 10_000]
    with pytest.raises(SceneError) as info:
        Scene.from_dict(data)
    for problem in info.value.problems:
        assert len(problem.message) < 300, problem.message[:400]
    assert "a list of 1000000 items" in str(info.value)


@pytest.mark.parametrize(
    "text",
    [
        DEMO.read_text().replace('"robot"', '"ro\\udcffbot"', 1),
        DEMO.read_text().replace('"path"', '"\\udcff": 1, "path"', 1),
        DEMO.read_text().replace('"limits"', '"note": "\\ud800", "limits"', 1),
    ],
)
def test_a_lone_surrogate_is_refused_where_it_sits(text: str) -> None:
    problems = refused(text)
    assert any("not valid Unicode" in p and not p.startswith(" ") for p in problems)
    for p in problems:
        p.encode("utf-8")  # the message itself can be printed and sent


def test_check_on_a_lone_surrogate_exits_2_without_a_traceback(tmp_path) -> None:
    data = demo_data()
    data["obstacles"][0]["name"] = "\udcff"
    path = tmp_path / "surrogate.json"
    path.write_text(json.dumps(data))  # written as the escape \udcff: valid UTF-8 JSON
    out = subprocess.run(
        [sys.executable, "-m", "scdm", "check", str(path)], capture_output=True, text=True
    )
    assert out.returncode == 2, out.stderr
    assert "obstacles[0].name: is not valid Unicode text" in out.stderr
    assert "Traceback" not in out.stderr


def test_counts_past_their_bounds_are_refused() -> None:
    data = demo_data()
    data["path"] = [data["path"][0]] + [[float(i), 0.0, 0.0] for i in range(1, 2000)]
    data["obstacles"] = [
        {"type": "sphere", "center": [0, 0, 1e5], "radius": 1.0, "name": f"s{i}"}
        for i in range(bounds.MAX_OBSTACLES + 1)
    ]
    with pytest.raises(SceneError) as info:
        Scene.from_dict(data)
    text = str(info.value)
    assert f"path: may have at most {bounds.MAX_CONTROL_POINTS} points" in text
    assert f"obstacles: may have at most {bounds.MAX_OBSTACLES} obstacles" in text


# ---------------------------------------------------------------------- plan and head bounds


@pytest.mark.parametrize(
    ("flags", "where"),
    [
        (["--period", "1e-7"], "--period"),
        (["--period", "5e-324"], "--period"),
        (["--period", "1e308"], "--period"),
        (["--v-max", "1e-9"], "--v-max"),
        (["--v-max", "1e308"], "--v-max"),
        (["--a-max", "5e-324"], "--a-max"),
        (["--a-max", "1e-9"], "--a-max"),
        (["--v-max", "1e-6"], "limits: a motion over"),
        (["--from", "1e308"], "--from"),
    ],
)
def test_plan_with_extreme_limits_exits_2_at_once(flags, where, capsys) -> None:
    code, err = run_cli(["plan", str(DEMO), *flags], capsys)
    assert code == 2 and f"error: {where}" in err, err


@pytest.mark.parametrize("spec", ["0:end:0.00025", "0:1e308:1", "0:end:5e-324"])
def test_head_specs_past_the_bound_exit_2(spec: str, capsys) -> None:
    code, err = run_cli(["follow", str(DEMO), f"--head={spec}"], capsys)
    assert code == 2 and "error: --head" in err and "more than" in err, err


def test_plan_size_bound_matches_a_real_plan() -> None:
    """The lower bound on samples never exceeds what R-SCP actually produces."""
    from scdm import plan

    scene = Scene.load(DEMO)
    traj = plan(scene, stop=600.0)
    lim = scene.limits
    low = bounds.min_plan_samples(600.0, v_max=lim.v_max, a_max=lim.a_max, period=lim.period)
    assert low <= traj.n_samples


# ---------------------------------------------------------------------- meshes of uploads


def _box_stl(path: pathlib.Path) -> None:
    path.write_bytes(trimesh.creation.box(extents=(10, 10, 10)).export(file_type="stl"))


def _with_mesh(**mesh: object) -> str:
    data = demo_data()
    data["obstacles"] = [{"type": "mesh", "name": "m", **mesh}]
    return json.dumps(data)


def test_uploaded_scenes_read_no_file_without_a_mesh_dir(tmp_path) -> None:
    _box_stl(tmp_path / "box.stl")
    for name in (str(tmp_path / "box.stl"), "box.stl", "../box.stl"):
        problems = refused(_with_mesh(file=name))
        assert problems == [
            "obstacles[0].file: mesh files are not read for an uploaded scene: embed the mesh as "
            '"vertices" and "faces", or have the app started with --mesh-dir'
        ]


def test_mesh_dir_admits_plain_names_and_hides_what_exists(tmp_path) -> None:
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    _box_stl(meshes / "box.stl")
    _box_stl(tmp_path / "secret.stl")
    (meshes / "escape.stl").symlink_to(tmp_path / "secret.stl")
    scene = Scene.from_json(_with_mesh(file="box.stl"), mesh_dir=meshes)
    assert len(scene.obstacles[0].mesh.faces) == 12
    for name in (str(tmp_path / "secret.stl"), "../secret.stl", "sub/../../secret.stl"):
        (message,) = refused(_with_mesh(file=name), mesh_dir=meshes)
        assert "no absolute path, no '..'" in message
    # An existing file outside (by a link), a missing file and a junk file: one message.
    (meshes / "junk.stl").write_bytes(b"not a mesh")
    messages = {
        refused(_with_mesh(file=name), mesh_dir=meshes)[0]
        for name in ("escape.stl", "missing.stl", "junk.stl")
    }
    assert messages == {
        "obstacles[0].file: is not a readable STL, OBJ or PLY mesh in the mesh directory"
    }


def test_embedded_meshes_round_trip() -> None:
    box = trimesh.creation.box(extents=(100, 100, 100))
    box.apply_translation((0, 0, 5000))
    text = _with_mesh(vertices=box.vertices.tolist(), faces=box.faces.tolist())
    scene = Scene.from_json(text)
    again = Scene.from_json(scene.to_json())
    assert again.obstacles[0] == scene.obstacles[0]
    assert again.obstacles[0].geometry.solid
    (message,) = refused(_with_mesh(vertices=[[0, 0, 0]], faces=[[0, 1, 2]]))
    assert message.startswith("obstacles[0].faces[0]: must be 3 vertex indices")
    many = [[0, 1, 2]] * (bounds.MAX_MESH_TRIANGLES + 1)
    (message,) = refused(_with_mesh(vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0]], faces=many))
    assert f"at most {bounds.MAX_MESH_TRIANGLES} mesh triangles" in message


def test_a_scene_file_may_still_name_meshes_beside_it(tmp_path) -> None:
    _box_stl(tmp_path / "box.stl")
    path = tmp_path / "scene.json"
    path.write_text(_with_mesh(file="box.stl"))
    assert len(Scene.load(path).obstacles) == 1


# ---------------------------------------------------------------------- port names


@pytest.mark.parametrize(
    "port",
    [
        "socket://127.0.0.1:9",
        "rfc2217://localhost:7000",
        "spy:///dev/pts/1?file=/tmp/victim",
        "hwgrep://.*",
        "loop://",
        "alt:///dev/ttyS0?class=PosixPollSerial",
        "/etc/passwd",
        "/dev/tty/../sda",
        "/dev/pts/1/../../sda",
        "",
    ],
)
def test_non_device_ports_are_refused_before_anything_opens(port: str, capsys) -> None:
    assert port_problems(port)
    with pytest.raises(ControllerError) as info:
        SerialController(port=port)
    assert "refused" in str(info.value) or "must name" in str(info.value)
    code, err = run_cli(["send", str(DEMO), "--controller", "serial", "--port", port], capsys)
    assert code == 2 and "error: --port" in err, err


@pytest.mark.parametrize(
    "port",
    ["/dev/ttyUSB0", "/dev/ttyACM1", "/dev/ttyS0", "/dev/pts/7", "/dev/tty.usbserial-A1",
     "/dev/serial/by-id/usb-FTDI_A1-if00"],
)  # fmt: skip
def test_device_paths_are_accepted(port: str) -> None:
    assert port_problems(port, windows=False) == []


@pytest.mark.parametrize("port", ["COM3", "com7", "\\\\.\\COM12"])
def test_com_ports_are_windows_only(port: str, tmp_path, monkeypatch, capsys) -> None:
    """Elsewhere ``COM1`` is a relative path: a file or FIFO in the working directory."""
    assert port_problems(port, windows=True) == []
    (problem,) = port_problems(port, windows=False)
    assert problem.location == "port"
    assert "COMn names a serial port on Windows only" in problem.message
    if sys.platform != "win32":
        monkeypatch.chdir(tmp_path)
        os.mkfifo(tmp_path / port)  # what the probe opened: a FIFO called com7
        code, err = run_cli(["send", str(DEMO), "--controller", "serial", "--port", port], capsys)
        assert code == 2 and "error: --port: " in err and "Windows only" in err


@pytest.mark.parametrize(
    "port", ["/dev/tty", "/dev/tty0", "/dev/tty1", "/dev/tty63", "/dev/console"]
)
def test_this_machines_terminals_are_refused_whatever_is_allowed(port: str, capsys) -> None:
    for allowed in ((), ("/dev/*",), ("*",)):
        (problem,) = port_problems(port, allowed=allowed, where="--port")
        assert "is a terminal or console of this machine, not a serial link" in problem.message
    code, err = run_cli(
        ["send", str(DEMO), "--controller", "serial", "--port", port, "--allow-port", "*"],
        capsys,
    )
    assert code == 2 and f"error: --port: {port!r} refused: {port} is a terminal" in err


BAUD_COMMANDS = {
    "send": [str(DEMO), "--controller", "serial", "--port", "/dev/pts/987654"],
    "teleop": [str(DEMO), "--controller", "serial", "--port", "/dev/pts/987654"],
    "info": [str(DEMO)],
    "device-sim": ["--links", "3"],
}


BAUDS = ["1000000000000000", "460801", "0", "-9600", "fast", "\u0664\u0666\u0660\u0668\u0660\u0660"]


def check_baud_refusal(code: int, err: str) -> None:
    assert code == 2, err
    assert "Traceback" not in err
    assert "error: argument --baud: " in err and "is not a standard baud rate" in err
    assert "use one of 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600" in err


@pytest.mark.parametrize("command", sorted(BAUD_COMMANDS))
@pytest.mark.parametrize("baud", BAUDS)
def test_a_baud_rate_off_the_standard_list_exits_2_naming_the_option(
    command: str, baud: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """The probe's ``--baud 1000000000000000`` printed a traceback (issue 22 item 8)."""
    with pytest.raises(SystemExit) as exited:
        scdm_main([command, *BAUD_COMMANDS[command], "--baud", baud])
    check_baud_refusal(int(exited.value.code or 0), capsys.readouterr().err)


@pytest.mark.parametrize("command", sorted(BAUD_COMMANDS))
def test_the_installed_commands_refuse_a_baud_rate_the_same_way(command: str) -> None:
    """As a user runs them: ``python -m scdm`` in its own process."""
    done = subprocess.run(
        [sys.executable, "-m", "scdm", command, *BAUD_COMMANDS[command], "--baud", BAUDS[0]],
        capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    check_baud_refusal(done.returncode, done.stderr)


def test_the_operator_may_allow_a_pattern() -> None:
    assert port_problems("loop://", allowed=("loop://",)) == []
    assert port_problems("socket://127.0.0.1:7000", allowed=("socket://127.0.0.1:*",)) == []
    assert port_problems("socket://10.0.0.1:7000", allowed=("socket://127.0.0.1:*",))
    controller = SerialController(port="loop://", allowed_ports=("loop://",))
    controller.close()


def test_excerpts_are_short_whatever_the_value() -> None:
    for value in (
        [0] * 10**6,
        "x" * 10**6,
        10**4000,
        {"k": list(range(100))},
        "\udcff" * 100,
        1e308,
    ):
        text = bounds.excerpt(value)
        assert len(text) <= bounds.EXCERPT_CHARS
        text.encode("utf-8")
    assert np.isinf(bounds.min_plan_samples(1.0, v_max=5e-324, a_max=1.0, period=1.0))


def test_running_out_of_memory_is_a_message_not_a_traceback(monkeypatch, capsys) -> None:
    from scdm.cli import check as cli_check

    def exhausted(*_args: object, **_kwargs: object) -> None:
        raise MemoryError

    monkeypatch.setattr(cli_check, "safety_report", exhausted)  # where a big scene runs out
    code, err = run_cli(["check", str(bundled_scene_path("first_reach"))], capsys)
    assert code == 2 and "scdm check ran out of memory" in err and "Traceback" not in err
