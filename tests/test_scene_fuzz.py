"""Fuzzing the scene loader: mutants of the bundled scenes load or are refused with a location.

Each example takes a bundled scene (``scdm/scene/scenes/*.json``) and applies
a few mutations: delete, replace or duplicate a key, swap a value's type,
put an extreme number or an odd string somewhere, nest a value deep, or
damage the JSON text itself. Whatever comes out, the loader must return a
:class:`~scdm.Scene` or raise :class:`~scdm.SceneError` whose every problem
says where (a field, or the position in the text); nothing else may escape,
and each example must finish within a generous deadline.
"""

from __future__ import annotations

import copy
import json
import pathlib

import hypothesis.strategies as st
from hypothesis import HealthCheck, example, given, settings

from scdm import InputError, Scene
from scdm.scene import bundled_scene_names, bundled_scene_path

SCENES = {name: json.loads(bundled_scene_path(name).read_text()) for name in bundled_scene_names()}

EXTREME_NUMBERS = [
    0,
    -1,
    1,
    2,
    -0.0,
    1e-9,
    5e-324,
    1e308,
    -1e308,
    10**401,
    -(10**401),
    2**63,
    1e16,
    0.5,
    12,
    200,
    201,
    10_000,
    10**6,
]
ODD_STRINGS = [
    "",
    " ",
    "\udcff",
    "\ud800x",
    "\x00",
    "<span style='position:fixed'>x</span>",
    "x" * 5000,
    "../../etc/passwd",
    "/dev/zero",
    "box.stl",
    "nan",
    "Infinity",
    "\u202e",
    "\n# heading",
    "drum",
    "points",
    "sphere",
    "mesh",
    "box",
    "capsule",
]

WHOLE_DOCUMENT = (
    "not valid JSON: ",  # with its line and column
    "nests arrays and objects",
    "the scene must be a JSON object",
    "not usable JSON",
    "is larger than",
)


def leaves(value: object) -> list[tuple]:
    """Every position in a JSON tree (containers included), iteratively: a mutant may nest
    1,000 deep, and a recursion that deep fails or not with the stack it starts from (which
    differs between drawing and replaying an example: Hypothesis calls that flaky)."""
    out: list[tuple] = []
    stack: list[tuple[object, tuple]] = [(value, ())]
    while stack:
        node, where = stack.pop()
        out.append(where)
        if isinstance(node, dict):
            stack.extend((v, (*where, k)) for k, v in reversed(node.items()))
        elif isinstance(node, list):
            stack.extend((v, (*where, i)) for i, v in reversed(list(enumerate(node))))
    return out


def copied(value: object) -> object:
    """A copy of a JSON subtree; one deeper than :data:`MAX_DUMP_DEPTH` is shared instead
    (``copy.deepcopy`` recurses, as :func:`leaves` must not)."""
    return value if nesting(value) > MAX_DUMP_DEPTH else copy.deepcopy(value)


MAX_DUMP_DEPTH = 500
"""Deepest tree a mutant's text is made from (far below the recursion limit)."""


def nesting(value: object) -> int:
    """How deep containers nest in a JSON tree (iteratively: it may be 1,000 deep)."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, dict | list):
            deepest = max(deepest, depth)
            children = node.values() if isinstance(node, dict) else node
            stack.extend((child, depth + 1) for child in children)
    return deepest


def get(tree: object, where: tuple) -> object:
    for key in where:
        tree = tree[key]  # type: ignore[index]
    return tree


def values() -> st.SearchStrategy[object]:
    scalar = st.one_of(
        st.sampled_from(EXTREME_NUMBERS),
        st.sampled_from(ODD_STRINGS),
        st.floats(allow_nan=False, allow_infinity=False),
        st.integers(),
        st.booleans(),
        st.none(),
        st.text(max_size=20),
    )
    return st.recursive(
        scalar,
        lambda inner: st.one_of(
            st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=8), inner, max_size=4)
        ),
        max_leaves=12,
    )


@st.composite
def mutants(draw: st.DrawFn) -> str:
    name = draw(st.sampled_from(sorted(SCENES)))
    tree = copy.deepcopy(SCENES[name])
    for _ in range(draw(st.integers(1, 4))):
        spots = leaves(tree)
        where = draw(st.sampled_from(spots))
        op = draw(
            st.sampled_from(["delete", "replace", "duplicate", "swap", "deep", "key", "wrap"])
        )
        if not where:
            if op == "replace":
                tree = draw(values())
            continue
        parent, key = get(tree, where[:-1]), where[-1]
        if not isinstance(parent, dict | list):
            continue
        if op == "delete":
            del parent[key]  # type: ignore[arg-type]
        elif op == "replace":
            parent[key] = draw(values())  # type: ignore[index]
        elif op == "duplicate" and isinstance(parent, list):
            parent.insert(key, copied(parent[key]))  # type: ignore[arg-type]
        elif op == "duplicate" and isinstance(parent, dict):
            parent[f"{key}"] = copied(parent[key])
        elif op == "swap":
            value = parent[key]  # type: ignore[index]
            parent[key] = (  # type: ignore[index]
                str(value) if not isinstance(value, str) else [value]
            )
        elif op == "deep":
            depth = draw(st.sampled_from([30, 33, 100, 1000]))
            value: object = parent[key]  # type: ignore[index]
            for _ in range(depth):
                value = [value]
            parent[key] = value  # type: ignore[index]
        elif op == "key" and isinstance(parent, dict):
            parent[draw(st.sampled_from(ODD_STRINGS))] = parent.pop(key)
        elif op == "wrap":
            parent[key] = {"value": parent[key]}  # type: ignore[index]
    # json.dumps of a tree deeper than the recursion limit fails or not with the stack depth
    # it is called at, which differs between drawing and replaying an example (Hypothesis
    # then refuses the strategy as flaky): decide by the tree's own depth instead.
    try:
        text = json.dumps(tree if nesting(tree) <= MAX_DUMP_DEPTH else SCENES[name])
    except ValueError:
        text = json.dumps(SCENES[name])
    damage = draw(st.sampled_from(["none", "none", "none", "truncate", "bytes"]))
    if damage == "truncate":
        text = text[: draw(st.integers(0, len(text)))]
    elif damage == "bytes":
        at = draw(st.integers(0, len(text)))
        text = (
            text[:at]
            + draw(st.sampled_from(["\x00", "}", "]", '"', ",", "\\", "1e999"]))
            + text[at:]
        )
    return text


@settings(
    max_examples=150,
    deadline=10_000,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(mutants())
@example('"\\udcff"')  # CI, seed of stop 25: a document that is one bad string
@example('["\\udcff"]')
def test_every_mutant_loads_or_is_refused_with_a_location(text: str) -> None:
    try:
        scene = Scene.from_json(text, name="mutant")
    except InputError as exc:
        assert exc.problems
        for problem in exc.problems:
            # A problem of the document as a whole is located by saying so (and where in the text).
            whole = problem.message.startswith(WHOLE_DOCUMENT)
            assert problem.field or whole, problem
            assert len(problem.message) < 600, problem.message[:200]
            str(problem).encode("utf-8")
        return
    assert isinstance(scene, Scene)
    Scene.from_json(scene.to_json())  # what loads also saves and loads again


def test_the_bundled_scenes_load_unchanged() -> None:
    for name in SCENES:
        Scene.load(bundled_scene_path(name))
    assert pathlib.Path(bundled_scene_path(next(iter(SCENES)))).is_file()
