"""Obstacle types and their parsing from scene JSON.

An obstacle is a closed solid that neither the robot body nor the planned
safety region (Section II-B of the paper) may enter. Four kinds are supported:

* :class:`Sphere` and :class:`Capsule` (a segment swept by a ball), exact and
  cheap, which is how the authors' demo scene describes its obstacles;
* :class:`Box`, an oriented box;
* :class:`MeshObstacle`, a triangle mesh, embedded in the scene as
  ``vertices`` and ``faces`` or read from an STL, OBJ or PLY file. A
  watertight mesh is a solid; any other mesh is a surface (only its triangles
  are obstacles).

Where mesh files may come from is the caller's choice (``base_dir`` for a
scene file the operator opened, ``mesh_dir`` for an uploaded scene, neither:
embedded meshes only); an uploaded scene can never make the server read a
file outside the mesh directory, nor learn whether one exists.

Every type is a frozen dataclass holding read-only arrays, so obstacles are
plain values that can be shared freely. :func:`parse_obstacles` turns the
scene's JSON list into obstacles and reports every problem it finds with its
location instead of raising, and :func:`obstacle_to_json` is its inverse.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import pathlib
import stat
from typing import TYPE_CHECKING, Any, NamedTuple, TypeAlias

import numpy as np

from scdm.errors import Problem, SceneError
from scdm.scene.bounds import (
    MAX_COORDINATE,
    MAX_MESH_TRIANGLES,
    MAX_OBSTACLES,
    excerpt,
    finite_float,
)

if TYPE_CHECKING:
    import trimesh
    from scipy.spatial import KDTree

__all__ = [
    "Box",
    "Capsule",
    "MeshObstacle",
    "Obstacle",
    "OBSTACLE_TYPES",
    "Sphere",
    "load_sphere_list",
    "obstacle_to_json",
    "parse_obstacles",
]

#: The ``"type"`` values a scene may use, in the order they are documented.
OBSTACLE_TYPES: tuple[str, ...] = ("sphere", "box", "capsule", "mesh")

_FIELDS: dict[str, tuple[str, ...]] = {
    "sphere": ("center", "radius"),
    "box": ("center", "size", "rotation_deg"),
    "capsule": ("a", "b", "radius"),
    "mesh": ("file", "vertices", "faces"),
}
MAX_NAME_CHARS = 200
"""Longest obstacle name."""
MAX_MESH_FILE_BYTES = 50_000_000
"""Largest mesh file read from the scene's folder or the mesh directory."""
_UNUSABLE_IN_MESH_DIR = "is not a readable STL, OBJ or PLY mesh in the mesh directory"
_COMMON_FIELDS: tuple[str, ...] = ("type", "name")
_MESH_SUFFIXES: tuple[str, ...] = (".stl", ".obj", ".ply")


def _frozen_vector(value: object, shape: tuple[int, ...], what: str) -> np.ndarray:
    """Return ``value`` as a read-only float64 array of ``shape`` with finite entries."""
    array = np.array(value, dtype=np.float64)
    if array.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what} must be finite, got {array.tolist()}")
    array.setflags(write=False)
    return array


def _positive(value: float, what: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{what} must be a positive finite number, got {value}")
    return value


@dataclasses.dataclass(frozen=True, eq=False)
class Sphere:
    """A solid ball.

    Attributes:
        center: Centre, shape (3,).
        radius: Radius, > 0.
        name: Name used in reports.
    """

    center: np.ndarray
    radius: float
    name: str = "obstacle"

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _frozen_vector(self.center, (3,), "center"))
        object.__setattr__(self, "radius", _positive(self.radius, "radius"))

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Sphere)
            and np.array_equal(self.center, other.center)
            and self.radius == other.radius
            and self.name == other.name
        )

    __hash__ = None  # type: ignore[assignment]


@dataclasses.dataclass(frozen=True, eq=False)
class Capsule:
    """A solid capsule: the points within ``radius`` of the segment ``a``-``b``.

    Attributes:
        a: First end of the axis, shape (3,).
        b: Second end of the axis, shape (3,); may equal ``a`` (a ball).
        radius: Radius, > 0.
        name: Name used in reports.
    """

    a: np.ndarray
    b: np.ndarray
    radius: float
    name: str = "obstacle"

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", _frozen_vector(self.a, (3,), "a"))
        object.__setattr__(self, "b", _frozen_vector(self.b, (3,), "b"))
        object.__setattr__(self, "radius", _positive(self.radius, "radius"))

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Capsule)
            and np.array_equal(self.a, other.a)
            and np.array_equal(self.b, other.b)
            and self.radius == other.radius
            and self.name == other.name
        )

    __hash__ = None  # type: ignore[assignment]


@dataclasses.dataclass(frozen=True, eq=False)
class Box:
    """A solid oriented box.

    Attributes:
        center: Centre, shape (3,).
        size: Full edge lengths along the box's own axes, shape (3,), all > 0.
        rotation: Rotation matrix (3, 3) whose columns are the box's axes in
            world coordinates; world = center + rotation @ local.
        name: Name used in reports.
    """

    center: np.ndarray
    size: np.ndarray
    rotation: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    name: str = "obstacle"

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _frozen_vector(self.center, (3,), "center"))
        size = _frozen_vector(self.size, (3,), "size")
        if not np.all(size > 0.0):
            raise ValueError(f"size must be positive, got {size.tolist()}")
        object.__setattr__(self, "size", size)
        rotation = _frozen_vector(self.rotation, (3, 3), "rotation")
        if not (
            np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6)
            and np.linalg.det(rotation) > 0.0
        ):
            raise ValueError("rotation must be a proper rotation matrix")
        object.__setattr__(self, "rotation", rotation)

    @property
    def half_size(self) -> np.ndarray:
        """Half edge lengths, shape (3,)."""
        return self.size / 2.0

    def vertices(self) -> np.ndarray:
        """The 8 corners in world coordinates, shape (8, 3)."""
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
        return self.center + (signs * self.half_size) @ self.rotation.T

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Box)
            and np.array_equal(self.center, other.center)
            and np.array_equal(self.size, other.size)
            and np.array_equal(self.rotation, other.rotation)
            and self.name == other.name
        )

    __hash__ = None  # type: ignore[assignment]


class MeshGeometry(NamedTuple):
    """Precomputed arrays and search trees of a mesh, for distance queries.

    Attributes:
        triangles: Corner coordinates, shape (F, 3, 3).
        centroids: Triangle centroids, shape (F, 3).
        radii: Distance from each centroid to its triangle's farthest corner, (F,).
        max_radius: The largest of ``radii``.
        centroid_tree: KD-tree over ``centroids``.
        vertex_tree: KD-tree over the mesh's vertices.
        bounds: Axis-aligned bounds, shape (2, 3).
        solid: Whether the mesh is watertight, so its inside is an obstacle too.
    """

    triangles: np.ndarray
    centroids: np.ndarray
    radii: np.ndarray
    max_radius: float
    centroid_tree: KDTree
    vertex_tree: KDTree
    bounds: np.ndarray
    solid: bool


class MeshBVH(NamedTuple):
    """A mesh's bounding-volume hierarchy and the normals that tell inside from outside.

    Attributes:
        model: The mesh as a python-fcl collision object (an OBB-RSS tree over
            its triangles), for nearest-triangle queries in O(log F).
        face_normals: (F, 3) unit normals (zero for degenerate triangles).
        edge_normals: (F, 3, 3) pseudonormal of each triangle's edge k (corners
            k, k+1): the sum of the unit normals of the faces sharing it.
        vertex_normals: (F, 3, 3) pseudonormal of each triangle's corner k: the
            sum of the incident faces' unit normals, each weighted by its angle there.
        oriented: Whether the mesh is consistently wound, so that the
            pseudonormals point out (or all in) everywhere.
    """

    model: Any
    face_normals: np.ndarray
    edge_normals: np.ndarray
    vertex_normals: np.ndarray
    oriented: bool


@dataclasses.dataclass(frozen=True, eq=False)
class MeshObstacle:
    """A triangle mesh obstacle: a solid if watertight, otherwise a surface.

    The mesh is treated as immutable once wrapped; do not edit it in place.

    Attributes:
        mesh: The triangles, at least one, with finite vertices.
        name: Name used in reports.
        source: The file reference as written in the scene (kept so that saving a
            scene writes the same relative path back).
    """

    mesh: trimesh.Trimesh
    name: str = "obstacle"
    source: str = ""

    def __post_init__(self) -> None:
        import trimesh  # only where a mesh is made or read: trimesh loads scipy.optimize (slow)

        if not isinstance(self.mesh, trimesh.Trimesh) or len(self.mesh.faces) == 0:
            raise ValueError("mesh must be a trimesh.Trimesh with at least one triangle")
        if not np.all(np.isfinite(self.mesh.vertices)):
            raise ValueError("mesh vertices must be finite")

    @functools.cached_property
    def geometry(self) -> MeshGeometry:
        """Arrays and trees used by the distance queries, built on first use."""
        from scipy.spatial import KDTree  # here: scipy.spatial is slow to import

        triangles = np.asarray(self.mesh.triangles, dtype=np.float64)
        centroids = triangles.mean(axis=1)
        radii = np.linalg.norm(triangles - centroids[:, None, :], axis=2).max(axis=1)
        vertices = np.asarray(self.mesh.vertices, dtype=np.float64)
        return MeshGeometry(
            triangles=triangles,
            centroids=centroids,
            radii=radii,
            max_radius=float(radii.max()),
            centroid_tree=KDTree(centroids),
            vertex_tree=KDTree(vertices),
            bounds=np.array([vertices.min(axis=0), vertices.max(axis=0)]),
            solid=bool(self.mesh.is_watertight),
        )

    @functools.cached_property
    def bvh(self) -> MeshBVH:
        """The mesh's bounding-volume hierarchy and pseudonormals, built on first use.

        The angle-weighted pseudonormals (Baerentzen and Aanaes, 2005) give the
        sign of the distance from the closest feature: a point is inside a
        closed, consistently wound mesh iff ``(p - q) . n < 0`` for its closest
        point q and the pseudonormal n of the face, edge or vertex q lies on.
        """
        import fcl  # only where a mesh is queried: a compiled extension

        vertices = np.asarray(self.mesh.vertices, dtype=np.float64)
        faces = np.asarray(self.mesh.faces, dtype=np.int64)
        model = fcl.BVHModel()
        model.beginModel(len(vertices), len(faces))
        model.addSubModel(vertices, faces)
        model.endModel()
        tri = vertices[faces]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(normal, axis=1)
        unit = normal / np.where(norm > 0.0, norm, 1.0)[:, None]
        # Edge k of a face runs from corner k to k + 1; faces sharing an edge add up.
        edges = np.sort(np.stack([faces, np.roll(faces, -1, axis=1)], axis=2), axis=2)
        _, which = np.unique(edges.reshape(-1, 2), axis=0, return_inverse=True)
        which = which.reshape(-1)
        edge_sum = np.zeros((which.max() + 1, 3))
        np.add.at(edge_sum, which, np.repeat(unit, 3, axis=0))
        # Corner angles, for the vertex pseudonormals.
        u = np.roll(tri, -1, axis=1) - tri
        v = np.roll(tri, 1, axis=1) - tri
        cos = np.einsum("fki,fki->fk", u, v) / np.maximum(
            np.linalg.norm(u, axis=2) * np.linalg.norm(v, axis=2), 1e-300
        )
        angles = np.arccos(np.clip(cos, -1.0, 1.0))
        vertex_sum = np.zeros((len(vertices), 3))
        np.add.at(
            vertex_sum, faces.reshape(-1), (angles[:, :, None] * unit[:, None]).reshape(-1, 3)
        )
        return MeshBVH(
            model=fcl.CollisionObject(model, fcl.Transform()),
            face_normals=unit,
            edge_normals=edge_sum[which].reshape(-1, 3, 3),
            vertex_normals=vertex_sum[faces],
            oriented=bool(self.mesh.is_winding_consistent),
        )

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, MeshObstacle)
            and self.name == other.name
            and self.source == other.source
            and np.array_equal(self.mesh.vertices, other.mesh.vertices)
            and np.array_equal(self.mesh.faces, other.mesh.faces)
        )

    __hash__ = None  # type: ignore[assignment]


Obstacle: TypeAlias = Sphere | Box | Capsule | MeshObstacle


# --------------------------------------------------------------------------- parsing


def _show(value: object) -> str:
    """A short rendering of a bad input value for a problem message."""
    return excerpt(value)


def _is_finite_number(value: object) -> bool:
    """True for a real, non-boolean number within +-MAX_COORDINATE (huge integers are not)."""
    number = finite_float(value)
    return number is not None and abs(number) <= MAX_COORDINATE


def _read_number(
    item: dict[str, Any], key: str, loc: str, problems: list[Problem], *, positive: bool
) -> float | None:
    """Read ``item[key]`` as a finite (and, if asked, positive) number."""
    if key not in item:
        problems.append(Problem(f"{loc}.{key}", "missing"))
        return None
    value = item[key]
    want = "a positive number" if positive else "a finite number"
    if finite_float(value) is None or (positive and value <= 0):  # type: ignore[operator]
        problems.append(Problem(f"{loc}.{key}", f"must be {want}, got {_show(value)}"))
        return None
    if not _is_finite_number(value):
        problems.append(Problem(f"{loc}.{key}", f"must be within +-{MAX_COORDINATE:g} (mm)"))
        return None
    return float(value)


def _read_vec3(
    item: dict[str, Any],
    key: str,
    loc: str,
    problems: list[Problem],
    *,
    positive: bool = False,
    required: bool = True,
) -> np.ndarray | None:
    """Read ``item[key]`` as a list of 3 finite (and, if asked, positive) numbers."""
    if key not in item:
        if required:
            problems.append(Problem(f"{loc}.{key}", "missing"))
        return None
    value = item[key]
    if not isinstance(value, list | tuple) or len(value) != 3:
        problems.append(Problem(f"{loc}.{key}", f"must be a list of 3 numbers, got {_show(value)}"))
        return None
    want = "a positive number" if positive else "a finite number"
    ok = True
    for j, entry in enumerate(value):
        if finite_float(entry) is None or (positive and entry <= 0):
            problems.append(Problem(f"{loc}.{key}[{j}]", f"must be {want}, got {_show(entry)}"))
            ok = False
        elif not _is_finite_number(entry):
            problems.append(Problem(f"{loc}.{key}[{j}]", f"must be within +-{MAX_COORDINATE:g}"))
            ok = False
    return np.array(value, dtype=np.float64) if ok else None


class _MeshBudget:
    """Mesh triangles still allowed in the scene (:data:`MAX_MESH_TRIANGLES` in all)."""

    def __init__(self) -> None:
        self.left = MAX_MESH_TRIANGLES

    def take(self, count: int, loc: str, problems: list[Problem]) -> bool:
        if count > self.left:
            problems.append(
                Problem(
                    loc,
                    f"has {count} triangles; a scene may have at most {MAX_MESH_TRIANGLES} "
                    f"mesh triangles in all ({self.left} left)",
                )
            )
            return False
        self.left -= count
        return True


class _MeshSources:
    """Where mesh files may come from: the scene's own folder, a mesh directory, or nowhere.

    ``base_dir`` (a scene file the operator opened): relative to it, or
    absolute, as written. ``mesh_dir`` (an uploaded scene): plain relative
    names inside it only; every failure gives one message, so an uploader
    learns nothing about which files exist. Neither: no files at all.
    """

    def __init__(self, base_dir: pathlib.Path | None, mesh_dir: pathlib.Path | None) -> None:
        self.base_dir = base_dir
        self.mesh_dir = None if base_dir is not None or mesh_dir is None else mesh_dir.resolve()

    @property
    def confined(self) -> bool:
        return self.base_dir is None

    def resolve(self, source: str, where: str, problems: list[Problem]) -> pathlib.Path | None:
        if self.base_dir is not None:
            path = pathlib.Path(source).expanduser()
            return path if path.is_absolute() else self.base_dir / path
        if self.mesh_dir is None:
            problems.append(
                Problem(
                    where,
                    "mesh files are not read for an uploaded scene: embed the mesh as "
                    '"vertices" and "faces", or have the app started with --mesh-dir',
                )
            )
            return None
        pure = pathlib.PurePosixPath(source)
        if (
            pure.is_absolute()
            or ".." in pure.parts
            or "\\" in source
            or ":" in source
            or source.startswith("~")
            or "\x00" in source
        ):
            problems.append(
                Problem(
                    where,
                    "must be a plain name inside the mesh directory (no absolute path, no '..')",
                )
            )
            return None
        path = (self.mesh_dir / pure).resolve()
        if not path.is_relative_to(self.mesh_dir):  # a symbolic link out of the directory
            problems.append(Problem(where, _UNUSABLE_IN_MESH_DIR))
            return None
        return path


def _load_mesh(
    item: dict[str, Any],
    loc: str,
    sources: _MeshSources,
    budget: _MeshBudget,
    problems: list[Problem],
) -> tuple[trimesh.Trimesh, str] | None:
    """The mesh of ``item``: embedded (vertices and faces) or from its ``file``."""
    embedded = "vertices" in item or "faces" in item
    if embedded and "file" in item:
        problems.append(Problem(f"{loc}.file", "give either a file or vertices and faces"))
        return None
    if embedded:
        mesh = _embedded_mesh(item, loc, budget, problems)
        return None if mesh is None else (mesh, "")
    if "file" not in item:
        problems.append(Problem(f"{loc}.file", "missing (or give vertices and faces)"))
        return None
    source = item["file"]
    if not isinstance(source, str) or not source.strip():
        problems.append(Problem(f"{loc}.file", f"must be a file path, got {_show(source)}"))
        return None
    suffix = pathlib.PurePath(source).suffix.lower()
    if suffix not in _MESH_SUFFIXES:
        problems.append(
            Problem(
                f"{loc}.file", f"unsupported mesh format {_show(suffix)} (use .stl, .obj or .ply)"
            )
        )
        return None
    path = sources.resolve(source, f"{loc}.file", problems)
    if path is None:
        return None
    mesh = _read_mesh_file(path, suffix, f"{loc}.file", sources, problems)
    if mesh is None or not budget.take(len(mesh.faces), f"{loc}.file", problems):
        return None
    return mesh, source


def _read_mesh_file(
    path: pathlib.Path, suffix: str, where: str, sources: _MeshSources, problems: list[Problem]
) -> trimesh.Trimesh | None:
    """Read a mesh file: a regular file of bounded size with finite triangles."""
    import trimesh  # only where a mesh is made or read: trimesh loads scipy.optimize (slow)

    def refuse(message: str) -> None:
        problems.append(Problem(where, _UNUSABLE_IN_MESH_DIR if sources.confined else message))

    shown = excerpt(str(path))
    try:
        info = os.stat(path)
    except (OSError, ValueError):
        refuse(f"file not found: {shown}")
        return None
    if not stat.S_ISREG(info.st_mode):
        refuse(f"not a regular file: {shown}")
        return None
    if info.st_size > MAX_MESH_FILE_BYTES:
        refuse(f"mesh file {shown} is larger than {MAX_MESH_FILE_BYTES} bytes")
        return None
    try:
        mesh = trimesh.load(path, file_type=suffix[1:], force="mesh")
    except Exception as exc:  # any reader failure means a bad input file
        refuse(f"cannot read mesh file {shown}: {excerpt(str(exc))}")
        return None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        refuse(f"no triangles in mesh file {shown}")
        return None
    vertices = np.asarray(mesh.vertices)
    if not np.all(np.isfinite(vertices)) or np.abs(vertices).max() > MAX_COORDINATE:
        refuse(f"vertex coordinates not finite or beyond +-{MAX_COORDINATE:g} in {shown}")
        return None
    return mesh


def _embedded_mesh(
    item: dict[str, Any], loc: str, budget: _MeshBudget, problems: list[Problem]
) -> trimesh.Trimesh | None:
    """A mesh given in the scene: ``vertices`` [[x, y, z], ...] and ``faces`` [[i, j, k], ...]."""
    import trimesh  # only where a mesh is made or read: trimesh loads scipy.optimize (slow)

    vertices, faces = item.get("vertices"), item.get("faces")
    if not isinstance(vertices, list) or not vertices:
        problems.append(
            Problem(f"{loc}.vertices", f"must be a non-empty list, got {_show(vertices)}")
        )
        return None
    if not isinstance(faces, list) or not faces:
        problems.append(Problem(f"{loc}.faces", f"must be a non-empty list, got {_show(faces)}"))
        return None
    if not budget.take(len(faces), f"{loc}.faces", problems):
        return None
    if len(vertices) > 3 * len(faces):
        problems.append(
            Problem(f"{loc}.vertices", f"has {len(vertices)} vertices for {len(faces)} faces")
        )
        return None
    for i, v in enumerate(vertices):
        if not (isinstance(v, list) and len(v) == 3 and all(_is_finite_number(x) for x in v)):
            problems.append(
                Problem(
                    f"{loc}.vertices[{i}]",
                    f"must be 3 numbers within +-{MAX_COORDINATE:g}, got {_show(v)}",
                )
            )
            return None
    n = len(vertices)
    for i, f in enumerate(faces):
        if not (
            isinstance(f, list)
            and len(f) == 3
            and all(isinstance(j, int) and not isinstance(j, bool) and 0 <= j < n for j in f)
        ):
            problems.append(
                Problem(
                    f"{loc}.faces[{i}]",
                    f"must be 3 vertex indices from 0 to {n - 1}, got {_show(f)}",
                )
            )
            return None
    mesh = trimesh.Trimesh(np.array(vertices, dtype=float), np.array(faces, dtype=np.int64))
    if len(mesh.faces) == 0:
        problems.append(Problem(f"{loc}.faces", "has no triangle of positive area"))
        return None
    return mesh


def _read_name(item: dict[str, Any], loc: str, index: int, problems: list[Problem]) -> str:
    name = item.get("name", f"obstacle[{index}]")
    if not isinstance(name, str) or not name.strip():
        problems.append(Problem(f"{loc}.name", f"must be a non-empty string, got {_show(name)}"))
        return f"obstacle[{index}]"
    if len(name) > MAX_NAME_CHARS:
        problems.append(Problem(f"{loc}.name", f"may have at most {MAX_NAME_CHARS} characters"))
        return f"obstacle[{index}]"
    return name


def _parse_one(
    item: object,
    loc: str,
    index: int,
    sources: _MeshSources,
    budget: _MeshBudget,
    problems: list[Problem],
) -> Obstacle | None:
    """Parse one obstacle object, appending every problem found to ``problems``."""
    if not isinstance(item, dict):
        problems.append(Problem(loc, f"must be an object with a 'type', got {_show(item)}"))
        return None
    kind = item.get("type")
    if not isinstance(kind, str) or kind not in _FIELDS:
        expected = ", ".join(OBSTACLE_TYPES)
        message = "missing" if "type" not in item else f"unknown obstacle type {_show(kind)}"
        problems.append(Problem(f"{loc}.type", f"{message} (expected one of {expected})"))
        return None
    allowed = _COMMON_FIELDS + _FIELDS[kind]
    for key in item:
        if key not in allowed:
            problems.append(
                Problem(
                    f"{loc}.{key}", f"unknown field for a {kind} (allowed: {', '.join(allowed)})"
                )
            )
    count = len(problems)
    name = _read_name(item, loc, index, problems)
    if kind == "sphere":
        center = _read_vec3(item, "center", loc, problems)
        radius = _read_number(item, "radius", loc, problems, positive=True)
        if len(problems) == count and center is not None and radius is not None:
            return Sphere(center=center, radius=radius, name=name)
    elif kind == "capsule":
        a = _read_vec3(item, "a", loc, problems)
        b = _read_vec3(item, "b", loc, problems)
        radius = _read_number(item, "radius", loc, problems, positive=True)
        if len(problems) == count and a is not None and b is not None and radius is not None:
            return Capsule(a=a, b=b, radius=radius, name=name)
    elif kind == "box":
        center = _read_vec3(item, "center", loc, problems)
        size = _read_vec3(item, "size", loc, problems, positive=True)
        angles = _read_vec3(item, "rotation_deg", loc, problems, required=False)
        if len(problems) == count and center is not None and size is not None:
            rotation = np.eye(3) if angles is None else _euler_matrix(angles)
            return Box(center=center, size=size, rotation=rotation, name=name)
    else:
        loaded = _load_mesh(item, loc, sources, budget, problems)
        if loaded is not None and len(problems) == count:
            return MeshObstacle(mesh=loaded[0], name=name, source=loaded[1])
    return None


def _euler_matrix(angles_deg: np.ndarray) -> np.ndarray:
    """Rotation for ``rotation_deg``: extrinsic rotations about x, then y, then z."""
    from scipy.spatial.transform import Rotation  # here: scipy.spatial is slow to import

    return Rotation.from_euler("xyz", angles_deg, degrees=True).as_matrix()


def parse_obstacles(
    value: object,
    *,
    location: str = "obstacles",
    base_dir: pathlib.Path | None = None,
    mesh_dir: pathlib.Path | None = None,
) -> tuple[list[Obstacle], list[Problem]]:
    """Parse a scene's obstacle list, collecting every problem instead of raising.

    Accepted entries (each may also have a ``"name"``, default ``"obstacle[i]"``)::

        {"type": "sphere", "center": [x, y, z], "radius": r}
        {"type": "box", "center": [x, y, z], "size": [sx, sy, sz],
         "rotation_deg": [rx, ry, rz]}          # optional; extrinsic x, y, z
        {"type": "capsule", "a": [x, y, z], "b": [x, y, z], "radius": r}
        {"type": "mesh", "file": "parts/pillar.stl"}   # STL, OBJ or PLY
        {"type": "mesh", "vertices": [[x, y, z], ...], "faces": [[i, j, k], ...]}

    Args:
        value: The decoded JSON value (expected: a list of objects).
        location: Where the list sits in the scene, used as the prefix of
            problem locations, e.g. ``obstacles[3].radius``.
        base_dir: The folder of the scene file the operator opened: mesh
            files are read relative to it (or by absolute path).
        mesh_dir: Without ``base_dir`` (an uploaded scene): the one folder
            mesh files may be read from, by plain relative names inside it.
            Without either, only embedded meshes are accepted.

    Returns:
        The obstacles that parsed cleanly, in order, and every problem found
        (bad types, NaN or infinite numbers, missing or unknown fields, unknown
        obstacle types, unreadable or empty mesh files, duplicate names). The
        input is usable only when the problem list is empty.
    """
    if not isinstance(value, list | tuple):
        return [], [Problem(location, f"must be a list of obstacles, got {_show(value)}")]
    if len(value) > MAX_OBSTACLES:
        message = f"may have at most {MAX_OBSTACLES} obstacles, got {len(value)}"
        return [], [Problem(location, message)]
    problems: list[Problem] = []
    obstacles: list[Obstacle] = []
    first_use: dict[str, int] = {}
    sources = _MeshSources(base_dir, mesh_dir)
    budget = _MeshBudget()
    for index, item in enumerate(value):
        loc = f"{location}[{index}]"
        obstacle = _parse_one(item, loc, index, sources, budget, problems)
        if isinstance(item, dict):
            name = item.get("name", f"obstacle[{index}]")
            if isinstance(name, str) and name in first_use:
                other = f"{location}[{first_use[name]}]"
                problems.append(Problem(f"{loc}.name", f"duplicate name {name!r} (also {other})"))
            elif isinstance(name, str):
                first_use[name] = index
        if obstacle is not None:
            obstacles.append(obstacle)
    return obstacles, problems


def _floats(array: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(array).ravel()]


def obstacle_to_json(obstacle: Obstacle) -> dict[str, Any]:
    """The scene JSON object for ``obstacle``; :func:`parse_obstacles` reads it back.

    A box's rotation is written as ``rotation_deg`` (extrinsic x, y, z Euler
    angles) and left out for an axis-aligned box. A mesh is written as its
    ``source`` file reference, so the file itself must be kept next to the scene;
    an embedded mesh (no source) as its vertices and faces.
    """
    if isinstance(obstacle, Sphere):
        return {
            "type": "sphere",
            "name": obstacle.name,
            "center": _floats(obstacle.center),
            "radius": obstacle.radius,
        }
    if isinstance(obstacle, Capsule):
        return {
            "type": "capsule",
            "name": obstacle.name,
            "a": _floats(obstacle.a),
            "b": _floats(obstacle.b),
            "radius": obstacle.radius,
        }
    if isinstance(obstacle, Box):
        out: dict[str, Any] = {
            "type": "box",
            "name": obstacle.name,
            "center": _floats(obstacle.center),
            "size": _floats(obstacle.size),
        }
        if not np.allclose(obstacle.rotation, np.eye(3), rtol=0.0, atol=1e-12):
            from scipy.spatial.transform import Rotation  # here: slow to import

            angles = Rotation.from_matrix(obstacle.rotation).as_euler("xyz", degrees=True)
            out["rotation_deg"] = _floats(angles)
        return out
    if isinstance(obstacle, MeshObstacle):
        if not obstacle.source:  # embedded: written back embedded
            return {
                "type": "mesh",
                "name": obstacle.name,
                "vertices": np.asarray(obstacle.mesh.vertices, dtype=float).tolist(),
                "faces": np.asarray(obstacle.mesh.faces, dtype=int).tolist(),
            }
        return {"type": "mesh", "name": obstacle.name, "file": obstacle.source}
    raise TypeError(f"not an obstacle: {obstacle!r}")


def load_sphere_list(text: str) -> list[Sphere]:
    """Read spheres in the authors' ``x,y,z,r;x,y,z,r;...`` format.

    This is line 1 of the C-CDHRM ``planning_results.txt``. Whitespace and a
    trailing ``;`` are allowed. Spheres are named ``obstacle[i]``.

    Raises:
        SceneError: With one problem per malformed entry (``spheres[i]``).
    """
    problems: list[Problem] = []
    spheres: list[Sphere] = []
    entries = [entry.strip() for entry in text.strip().split(";")]
    if entries and not entries[-1]:
        entries.pop()
    for index, entry in enumerate(entries):
        loc = f"spheres[{index}]"
        parts = [part.strip() for part in entry.split(",")]
        try:
            numbers_ = [float(part) for part in parts]
        except ValueError:
            problems.append(Problem(loc, f"must be 4 numbers x,y,z,r, got {_show(entry)}"))
            continue
        if len(numbers_) != 4 or not all(math.isfinite(x) for x in numbers_):
            problems.append(Problem(loc, f"must be 4 finite numbers x,y,z,r, got {_show(entry)}"))
        elif numbers_[3] <= 0:
            problems.append(Problem(loc, f"radius must be positive, got {_show(numbers_[3])}"))
        else:
            spheres.append(Sphere(np.array(numbers_[:3]), numbers_[3], f"obstacle[{index}]"))
    if problems:
        raise SceneError(problems)
    return spheres
