"""Scene files: robot, path, obstacles and limits in one JSON document.

Units are millimetres, seconds, mm/s and mm/s^2; angles are degrees in files
and radians in code. The loader checks everything and reports every problem
with its location (``robot.link_length``, ``path[3][1]``) in a
:class:`~scdm.SceneError`, never a traceback. Every input is bounded
(:mod:`scdm.scene.bounds`): file size, nesting, counts and magnitudes.

Mesh obstacles: a scene opened from a file (:meth:`Scene.load`) may name mesh
files relative to its own folder. A scene from anywhere else (an upload) may
only embed its meshes (``vertices`` and ``faces``) or name files in the
``mesh_dir`` the operator gave; see :func:`scdm.scene.obstacles.parse_obstacles`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from typing import Any

import numpy as np

from scdm.errors import FieldPath, Problem, ScdmError, SceneError
from scdm.scene.bounds import (
    MAX_CONTROL_POINTS,
    MAX_COORDINATE,
    MAX_N_LINKS,
    MAX_NESTING,
    MAX_SCENE_BYTES,
    excerpt,
    finite_float,
    json_nesting,
    limit_problems,
    read_text_file,
    tree_problems,
)
from scdm.scene.cable_geometry import parse_robot_cables
from scdm.scene.obstacles import Obstacle, obstacle_to_json, parse_obstacles
from scdm.scene.physics import physics_problems
from scdm.scene.robot import DrumBase, PointsBase, Robot
from scdm.tolerances import (
    DEGENERATE_RTOL,
    DRUM_SNAP,
    DRUM_TOLERANCE,
    LENGTH_RTOL,
    SPACING_RTOL,
)


@dataclasses.dataclass(frozen=True)
class Limits:
    """Motion limits: joint-point speed and acceleration, and the control period."""

    v_max: float = 50.0
    a_max: float = 500.0
    period: float = 0.02


@dataclasses.dataclass(frozen=True)
class Scene:
    """Everything one planning problem needs.

    Attributes:
        robot: the manipulator and its base.
        path: (K, 3) path control points; path[0] is where the head starts.
        obstacles: obstacles, as parsed by :mod:`scdm.scene.obstacles`.
        limits: motion limits.
        name: a label (the file's stem when loaded).
        extra: unknown top-level fields, kept so that saving loses nothing.
    """

    robot: Robot
    path: np.ndarray
    obstacles: tuple[Obstacle, ...] = ()
    limits: Limits = Limits()
    name: str = "scene"
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    @staticmethod
    def load(path: str | pathlib.Path) -> Scene:
        """Read and validate a scene file (a regular file of at most 5 MB, UTF-8 JSON).

        Mesh obstacles may name files relative to the scene's folder.

        Raises:
            SceneError: the file is missing, not a regular file, too large,
                not UTF-8 JSON, or has bad fields.
        """
        file = pathlib.Path(path)
        try:
            text = read_text_file(file)
        except ScdmError as exc:
            raise SceneError(exc.problems) from None
        return Scene.from_json(text, name=file.stem, base_dir=file.parent)

    @staticmethod
    def from_json(
        text: str,
        *,
        name: str = "scene",
        base_dir: pathlib.Path | None = None,
        mesh_dir: pathlib.Path | None = None,
    ) -> Scene:
        """Parse scene JSON text (see :meth:`load` and :meth:`from_dict`)."""
        if len(text) > MAX_SCENE_BYTES:
            raise SceneError(Problem("", f"is larger than {MAX_SCENE_BYTES} bytes"))
        depth = json_nesting(text)
        if depth > MAX_NESTING:
            raise SceneError(
                Problem("", f"nests arrays and objects {depth} deep, more than {MAX_NESTING}")
            )
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise SceneError(
                Problem("", f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}")
            ) from None
        except (ValueError, RecursionError) as exc:  # e.g. an integer of over 4300 digits
            raise SceneError(Problem("", f"not usable JSON: {excerpt(str(exc))}")) from None
        return Scene.from_dict(data, name=name, base_dir=base_dir, mesh_dir=mesh_dir)

    @staticmethod
    def from_dict(
        data: object,
        *,
        name: str = "scene",
        base_dir: pathlib.Path | None = None,
        mesh_dir: pathlib.Path | None = None,
    ) -> Scene:
        """Build a scene from already-decoded JSON.

        Args:
            data: the decoded JSON.
            name: the scene's label.
            base_dir: the folder of the scene file the operator opened: mesh
                files are found relative to it (or by absolute path). None for
                a scene from elsewhere (an upload).
            mesh_dir: for a scene without ``base_dir``, the one folder its mesh
                files may come from (relative names inside it only). Without
                either, mesh obstacles must embed their vertices and faces.
        """
        # A document that is not an object is refused as such, whatever it holds.
        problems = tree_problems(data) if isinstance(data, dict) else []
        if problems:
            raise SceneError(problems)
        p = _Parser()
        scene = p.scene(data, name=name, base_dir=base_dir, mesh_dir=mesh_dir)
        if p.problems or scene is None:
            raise SceneError(p.problems)
        return scene

    def to_dict(self) -> dict[str, Any]:
        """The scene as JSON-ready data (the inverse of :meth:`from_dict`)."""
        r = self.robot
        if isinstance(r.base, DrumBase):
            base: dict[str, Any] = {
                "type": "drum",
                "center": r.base.center.tolist(),
                "radius": r.base.radius,
                "axis": r.base.axis.tolist(),
            }
        else:
            base = {"type": "points", "points": r.base.points.tolist(), "up": r.base.up.tolist()}
        cables = dataclasses.asdict(r.cables)
        del cables["joint_limit_deg"]  # the robot's own joint limit
        robot = {
            "n_links": r.n_links,
            "link_length": r.link_length,
            "link_diameter": r.link_diameter,
            "joint_limit_deg": file_degrees(r.joint_limit),
            "planning_limit_deg": file_degrees(r.planning_limit),
            "base": base,
            "cables": cables,
        }
        return {
            "robot": robot,
            "path": self.path.tolist(),
            "obstacles": [_obstacle_json(o) for o in self.obstacles],
            "limits": dataclasses.asdict(self.limits),
            **self.extra,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    def with_path(self, path: np.ndarray) -> Scene:
        """The same scene with another path (validated like a loaded one)."""
        data = self.to_dict()
        data["path"] = np.asarray(path, dtype=float).tolist()
        p = _Parser()
        scene = p.scene(
            data, name=self.name, base_dir=None, mesh_dir=None, obstacles=self.obstacles
        )
        if p.problems or scene is None:
            raise SceneError(p.problems)
        return scene


def file_degrees(radians: float) -> float:
    """An angle in degrees as a scene file gives it: the shortest decimal that reads back exactly.

    ``math.degrees(math.radians(30.0))`` is 29.999999999999996; a file that
    said 30 must be written back as 30. The shortest decimal (fewest
    significant digits) whose :func:`math.radians` is ``radians`` again is
    the value read for every angle given with up to 15 significant digits,
    and loading what is written gives the same radians. (An angle computed in
    radians may have no such degree value; then the nearest is written.)
    """
    deg = math.degrees(radians)
    if not math.isfinite(deg):
        return deg
    candidates = [float(f"{deg:.{digits}g}") for digits in range(1, 18)]
    candidates += [math.nextafter(deg, math.inf), math.nextafter(deg, -math.inf)]
    return next((d for d in candidates if math.radians(d) == radians), deg)


def _obstacle_json(ob: Obstacle | dict[str, Any]) -> dict[str, Any]:
    if isinstance(ob, dict):
        return ob
    return obstacle_to_json(ob)


class _Parser:
    """Collects every problem instead of stopping at the first."""

    def __init__(self) -> None:
        self.problems: list[Problem] = []

    def err(self, where: FieldPath, message: str) -> None:
        self.problems.append(Problem(where, message))

    def scene(
        self,
        data: object,
        *,
        name: str,
        base_dir: pathlib.Path | None,
        mesh_dir: pathlib.Path | None,
        obstacles: tuple[Obstacle, ...] | None = None,
    ) -> Scene | None:
        if not isinstance(data, dict):
            self.err((), f"the scene must be a JSON object, got {type(data).__name__}")
            return None
        for key in ("robot", "path"):
            if key not in data:
                self.err((key,), "is missing")
        robot_data = data.get("robot")
        path = (
            self.points(data["path"], ("path",), min_count=2, max_count=MAX_CONTROL_POINTS)
            if "path" in data
            else None
        )
        robot = self.robot(robot_data, path) if robot_data is not None else None
        if obstacles is None:
            obstacles = tuple(self.obstacles(data.get("obstacles", []), base_dir, mesh_dir))
        limits = self.limits(data.get("limits", {}))
        self.problems += physics_problems(data.get("physics"))[1]  # used by scdm.physics
        if path is not None:
            # The solver's own tolerance, so that every scene that loads also solves.
            tiny = LENGTH_RTOL * (robot.link_length if robot is not None else 1.0)
            for i in np.flatnonzero(np.linalg.norm(np.diff(path, axis=0), axis=1) <= tiny):
                self.err(("path", int(i) + 1), "repeats the previous control point")
        if robot is None or path is None or limits is None:
            return None
        known = {"robot", "path", "obstacles", "limits"}
        extra = {k: v for k, v in data.items() if k not in known}
        return Scene(robot, path, tuple(obstacles), limits, name, extra)

    def number(self, value: object, where: FieldPath, *, positive: bool = True) -> float | None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.err(where, f"must be a number, got {excerpt(value)}")
            return None
        number = finite_float(value)
        if number is None and not isinstance(value, int):
            self.err(where, f"must be finite, got {excerpt(value)}")
            return None
        if number is None or abs(number) > MAX_COORDINATE:
            self.err(where, f"must be within +-{MAX_COORDINATE:g} (mm), got {excerpt(value)}")
            return None
        if positive and number <= 0:
            self.err(where, f"must be positive, got {excerpt(value)}")
            return None
        return number

    def vector(self, value: object, where: FieldPath) -> np.ndarray | None:
        if not isinstance(value, list) or len(value) != 3:
            self.err(where, f"must be a list of 3 numbers [x, y, z], got {excerpt(value)}")
            return None
        out = [self.number(v, (*where, i), positive=False) for i, v in enumerate(value)]
        return None if any(v is None for v in out) else np.array(out, dtype=float)

    def points(
        self, value: object, where: FieldPath, *, min_count: int, max_count: int
    ) -> np.ndarray | None:
        if not isinstance(value, list):
            self.err(where, f"must be a list of [x, y, z] points, got {type(value).__name__}")
            return None
        if len(value) < min_count:
            self.err(where, f"needs at least {min_count} points, got {len(value)}")
            return None
        if len(value) > max_count:
            self.err(where, f"may have at most {max_count} points, got {len(value)}")
            return None
        pts = [self.vector(v, (*where, i)) for i, v in enumerate(value)]
        return None if any(p is None for p in pts) else np.array(pts)

    def robot(self, data: object, path: np.ndarray | None) -> Robot | None:
        if not isinstance(data, dict):
            self.err(("robot",), "must be an object")
            return None
        n = data.get("n_links")
        if isinstance(n, bool) or not isinstance(n, int) or not 2 <= n <= MAX_N_LINKS:
            self.err(
                ("robot", "n_links"),
                f"must be an integer from 2 to {MAX_N_LINKS}, got {excerpt(n)}",
            )
            n = None
        fields = {}
        for key in ("link_length", "link_diameter"):
            if key not in data:
                self.err(("robot", key), "is missing")
            else:
                fields[key] = self.number(data[key], ("robot", key))
        limit = self.angle(data.get("joint_limit_deg", 30.0), ("robot", "joint_limit_deg"))
        plan = self.angle(
            data.get("planning_limit_deg", data.get("joint_limit_deg", 30.0)),
            ("robot", "planning_limit_deg"),
        )
        if "base" not in data:
            self.err(("robot", "base"), "is missing")
            return None
        length = fields.get("link_length")
        if n is None or length is None or fields.get("link_diameter") is None:
            return None
        base = self.base(data["base"], n, length, path)
        cables, problems = parse_robot_cables(
            data.get("cables"),
            joint_limit_deg=None if limit is None else file_degrees(limit),
            link_length=length,
            link_diameter=fields["link_diameter"],
            location="robot.cables",
        )
        self.problems += problems
        if base is None or limit is None or plan is None:
            return None
        return Robot(n, length, fields["link_diameter"], base, limit, plan, cables)

    def angle(self, value: object, where: FieldPath) -> float | None:
        deg = self.number(value, where)
        if deg is not None and deg >= 90.0:
            self.err(where, f"must be below 90 degrees, got {deg}")
            return None
        return None if deg is None else math.radians(deg)

    def base(
        self, data: object, n: int, length: float, path: np.ndarray | None
    ) -> DrumBase | PointsBase | None:
        where: FieldPath = ("robot", "base")
        if not isinstance(data, dict) or data.get("type") not in ("drum", "points"):
            self.err((*where, "type"), 'must be "drum" or "points"')
            return None
        if data["type"] == "drum":
            return self.drum(data, length, path)
        pts = self.points(data.get("points"), (*where, "points"), min_count=2, max_count=n + 1)
        up = self.vector(data.get("up", [0.0, 0.0, 1.0]), (*where, "up"))
        if pts is None or up is None:
            return None
        if len(pts) != n + 1:
            self.err((*where, "points"), f"needs n_links + 1 = {n + 1} points, got {len(pts)}")
            return None
        gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        for i in np.flatnonzero(np.abs(gaps - length) > SPACING_RTOL * length):
            self.err(
                (*where, "points", int(i) + 1),
                f"is {gaps[i]:.6f} mm from the previous point; must be link_length {length} mm",
            )
        if path is not None:
            if np.linalg.norm(pts[-1] - path[0]) > LENGTH_RTOL * length:
                self.err((*where, "points", n), f"must equal path[0] {path[0].tolist()}")
            path[0] = pts[-1]  # equal within rounding: make it exact
        return PointsBase(pts, up)

    def drum(self, data: dict, length: float, path: np.ndarray | None) -> DrumBase | None:
        where: FieldPath = ("robot", "base")
        center = self.vector(data.get("center"), (*where, "center"))
        radius = self.number(data.get("radius"), (*where, "radius"))
        axis = self.vector(data.get("axis"), (*where, "axis"))
        if center is None or radius is None or axis is None:
            return None
        if np.linalg.norm(axis) < DEGENERATE_RTOL:
            self.err((*where, "axis"), "must not be zero")
            return None
        if radius <= length / 2:
            self.err((*where, "radius"), f"must exceed link_length / 2 = {length / 2} mm")
            return None
        drum = DrumBase(center, radius, axis)
        if path is not None:
            off = drum.circle_error(path[0])
            if off > DRUM_TOLERANCE:
                self.err(
                    ("path", 0),
                    f"must lie on the drum circle (radius {radius} about "
                    f"{center.tolist()}), but is {off:.4f} mm off it",
                )
                return None
            if off > DRUM_SNAP:  # on the circle within the tolerance: put it exactly there
                path[0] = drum.circle_points(path[0], 0.0)
        return drum

    def obstacles(
        self, data: object, base_dir: pathlib.Path | None, mesh_dir: pathlib.Path | None
    ) -> list[Obstacle]:
        obstacles, problems = parse_obstacles(
            data, location="obstacles", base_dir=base_dir, mesh_dir=mesh_dir
        )
        self.problems += problems
        return obstacles

    def limits(self, data: object) -> Limits | None:
        if not isinstance(data, dict):
            self.err(("limits",), "must be an object")
            return None
        default = Limits()
        raw = {k: data.get(k, getattr(default, k)) for k in ("v_max", "a_max", "period")}
        problems = limit_problems(raw)
        if problems:
            self.problems += problems
            return None
        return Limits(**{k: float(v) for k, v in raw.items()})
