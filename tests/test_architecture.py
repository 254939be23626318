"""The package's layering: imports run one way, stage by stage, and ``import scdm`` stays light.

Stages (see each subpackage's docstring): errors/tolerances/rotations -> scene -> model ->
scp -> motion -> safety | hardware -> route -> physics -> cli. A module may import modules of
earlier stages and of its own subpackage, never a later stage or a peer (safety and hardware are
peers).
Every import counts, also one inside a function or under ``TYPE_CHECKING``.
"""

from __future__ import annotations

import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCDM = ROOT / "scdm"
APP = ROOT / "app"

STAGES = {
    "scdm.errors": 0,
    "scdm.tolerances": 0,
    "scdm.rotations": 0.5,  # uses scdm.tolerances
    "scdm.scene": 1,
    "scdm.model": 2,
    "scdm.scp": 3,
    "scdm.motion": 4,
    "scdm.safety": 5,
    "scdm.hardware": 5,
    "scdm.route": 5.5,  # above safety; reads hardware's actuator checks
    "scdm.physics": 5.6,  # above hardware: its controller is a simulated controller
    "scdm.cli": 6,
}
TOP = 7  # scdm/__init__.py and scdm/__main__.py gather the stages


def _module_name(path: pathlib.Path, root: pathlib.Path, package: str) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join([package, *parts])


def _imports(path: pathlib.Path, module: str) -> set[str]:
    """Every module ``path`` imports (absolute names; relative imports resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                name = f"{base}.{node.module}" if node.module else base
            else:
                name = node.module or ""
            out.add(name)
            # ``from scdm.cli import send`` imports the module scdm.cli.send
            out.update(f"{name}.{alias.name}" for alias in node.names)
    return out


def _graph(root: pathlib.Path, package: str) -> dict[str, set[str]]:
    modules = {_module_name(p, root, package): p for p in sorted(root.rglob("*.py"))}
    return {
        name: {i for i in _imports(path, name) if i in modules and i != name}
        for name, path in modules.items()
    }


def _stage(module: str) -> float:
    if module in ("scdm", "scdm.__main__"):
        return TOP
    for prefix, stage in STAGES.items():
        if module == prefix or module.startswith(prefix + "."):
            return stage
    raise AssertionError(f"{module} belongs to no stage: add it to STAGES")


def _subpackage(module: str) -> str:
    return ".".join(module.split(".")[:2])


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph``, or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_every_module_belongs_to_a_stage_and_imports_only_earlier_ones() -> None:
    graph = _graph(SCDM, "scdm")
    wrong = []
    for module, imported in graph.items():
        for other in imported:
            if other in ("scdm", "scdm.__main__"):
                wrong.append(f"{module} imports the top-level {other}")
                continue
            same = _subpackage(module) == _subpackage(other)
            if not same and _stage(other) >= _stage(module):
                wrong.append(f"{module} (stage {_stage(module)}) imports {other}")
    assert not wrong, "\n".join(sorted(wrong))


APP_STAGES = {
    "scdm_app._units": 0,
    "scdm_app._markup": 0,
    "scdm_app.state": 1,
    "scdm_app.compute": 2,
    "scdm_app.robot": 3,
    "scdm_app.server": 4,
    "scdm_app.view": 5,
    "scdm_app.panels": 6,
}
"""The app's stages: shared helpers -> state -> compute -> robot -> server -> view -> panels,
then ``_app`` (which wires them), ``_main`` (start-up) and the package on top."""
APP_TOP = {"scdm_app._app": 7, "scdm_app._main": 8, "scdm_app": 9, "scdm_app.__main__": 9}
NO_VISER = ("scdm_app._units", "scdm_app._markup", "scdm_app.state", "scdm_app.compute")
NO_VISER += ("scdm_app.robot",)
"""The stages that are plain Python on scdm: the state model and what is computed from it."""


def _app_stage(module: str) -> float:
    if module in APP_TOP:
        return APP_TOP[module]
    for prefix, stage in APP_STAGES.items():
        if module == prefix or module.startswith(prefix + "."):
            return stage
    raise AssertionError(f"{module} belongs to no stage of the app: add it to APP_STAGES")


def test_every_app_module_belongs_to_a_stage_and_imports_only_earlier_ones() -> None:
    graph = _graph(APP, "scdm_app")
    wrong = []
    for module, imported in graph.items():
        for other in imported:
            same = module not in APP_TOP and _subpackage(module) == _subpackage(other)
            if not same and _app_stage(other) >= _app_stage(module):
                wrong.append(f"{module} (stage {_app_stage(module)}) imports {other}")
    assert not wrong, "\n".join(sorted(wrong))


def test_the_app_state_and_compute_stages_never_import_viser() -> None:
    graph = _graph(APP, "scdm_app")
    for path in sorted(APP.rglob("*.py")):
        module = _module_name(path, APP, "scdm_app")
        if not module.startswith(NO_VISER):
            continue
        top = {name.split(".")[0] for name in _imports(path, module)}
        assert "viser" not in top, f"{module} imports viser"
        later = [m for m in graph[module] if not m.startswith(NO_VISER)]
        assert not later, f"{module} imports {later}, which may use viser"


def test_the_apps_subpackages_are_its_stages() -> None:
    packages = {p.parent.name for p in APP.glob("*/__init__.py")}
    assert {f"scdm_app.{name}" for name in packages} == {
        name for name in APP_STAGES if not name.split(".")[1].startswith("_")
    }


@pytest.mark.parametrize(("root", "package"), [(SCDM, "scdm"), (APP, "scdm_app")])
def test_no_import_cycles(root: pathlib.Path, package: str) -> None:
    assert _cycle(_graph(root, package)) is None


def test_the_library_imports_neither_the_app_nor_viser_nor_the_benchmarks() -> None:
    for path in sorted(SCDM.rglob("*.py")):
        top = {name.split(".")[0] for name in _imports(path, _module_name(path, SCDM, "scdm"))}
        assert not top & {"viser", "scdm_app", "app", "benchmarks", "toppra"}, path


def test_import_scdm_loads_no_optimiser_and_no_mesh_library() -> None:
    code = (
        "import sys, scdm\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('toppra', 'trimesh', 'viser')"
        " or m.startswith('scipy.optimize'))\n"
        "print(','.join(heavy))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert done.stdout.strip() == ""


def test_the_public_api_is_small_and_importable() -> None:
    import scdm

    assert len(scdm.__all__) <= 20
    for name in scdm.__all__:
        assert getattr(scdm, name) is not None


def test_the_viser_pin_admits_exactly_the_release_the_compat_module_knows() -> None:
    import tomllib

    from scdm_app.server.viser_compat import SUPPORTED_VIEWER

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    (pin,) = [d for d in project["dependencies"] if d.startswith("viser")]
    major, minor, _ = SUPPORTED_VIEWER.split(".")
    assert pin == f"viser>={SUPPORTED_VIEWER},<{major}.{int(minor) + 1}", pin


def test_the_seed_governs_the_examples_in_ci_too() -> None:
    """CI prints a seed that replays a run: no test may be derandomized (under a CI
    variable Hypothesis loads its "ci" profile, derandomize=True, which fixed them)."""
    from hypothesis import settings

    assert settings().derandomize is False


def test_every_subpackage_is_installed_by_a_plain_install() -> None:
    """setuptools installs only the packages pyproject.toml lists: a new stage must be listed
    (CI's wheel install found ``scdm.route`` missing)."""
    import tomllib

    listed = set(
        tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    found = {_module_name(p, SCDM, "scdm") for p in SCDM.rglob("__init__.py")}
    found |= {_module_name(p, APP, "scdm_app") for p in APP.rglob("__init__.py")}
    assert found == listed, (sorted(found - listed), sorted(listed - found))
