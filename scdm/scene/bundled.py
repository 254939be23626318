"""The scenes that ship with scdm, as package data (``scdm/scene/scenes/*.json``).

They are found with :mod:`importlib.resources`, so a plain (non-editable)
install has them too.
"""

from __future__ import annotations

import importlib.resources
import pathlib

from scdm.errors import InputError, Problem

DEMO_SCENE = "ccdhrm_demo"
"""The authors' C-CDHRM scene (with its 80 spherical obstacles): the command line's default."""

APP_SCENE = "first_reach"
"""The scene the web app opens on: clear of its obstacles and inside every limit, so that
checking, planning, sending and Live mode all work on it (the demo's first send is refused:
a joint angle exceeds 30 deg)."""


def _scenes_dir() -> pathlib.Path:
    # An installed package on a file system: the resource is a real path (zip imports of
    # scdm are not supported, since scene files name mesh files next to them).
    return pathlib.Path(str(importlib.resources.files("scdm.scene").joinpath("scenes")))


def bundled_scene_names() -> list[str]:
    """Names of the bundled scenes (file stems), sorted."""
    return sorted(p.stem for p in _scenes_dir().glob("*.json"))


def bundled_scene_path(name: str = DEMO_SCENE) -> pathlib.Path:
    """Path of the bundled scene ``name`` (see :func:`bundled_scene_names`).

    Raises:
        InputError: there is no bundled scene of that name.
    """
    # Only a listed name is joined to the folder: a name from a browser may hold "../".
    if name not in bundled_scene_names():
        known = ", ".join(bundled_scene_names())
        raise InputError(Problem("scene", f"no bundled scene {name!r} (bundled: {known})"))
    return _scenes_dir() / f"{name}.json"


def demo_scene_path() -> pathlib.Path:
    """Path of the built-in demo scene (the authors' C-CDHRM scene with 80 obstacles)."""
    return bundled_scene_path(DEMO_SCENE)


def app_scene_path() -> pathlib.Path:
    """Path of the scene the web app opens on by default (:data:`APP_SCENE`)."""
    return bundled_scene_path(APP_SCENE)


__all__ = [
    "APP_SCENE",
    "DEMO_SCENE",
    "app_scene_path",
    "bundled_scene_names",
    "bundled_scene_path",
    "demo_scene_path",
]
