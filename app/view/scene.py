"""The 3D scene: turns a scene and computed frames into viser scene nodes.

The world is drawn in metres (viser's camera, grid and gizmo defaults suit
metres); scene files are in millimetres, so every coordinate is scaled by
:data:`~scdm_app._units.MM` on the way in and by ``1 / MM`` on the way out. Repeated shapes
(links, joints, control points, spheres, boxes) are instanced batched
meshes, so a 100-link robot on a 500-point path is a handful of nodes whose
instance arrays are updated in place.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import trimesh
import viser
import viser.transforms

from scdm import DrumBase, Scene
from scdm.scene.obstacles import Box, Capsule, MeshObstacle, Sphere

from .._units import MM
from ..compute.frames import COLLIDING, FINE, NEAR, OVER, WOUND, Frame, RegionChunk

STATUS_COLORS = {
    FINE: (40, 110, 215),
    NEAR: (245, 190, 40),
    OVER: (245, 110, 30),
    COLLIDING: (220, 30, 40),
    WOUND: (70, 95, 130),
}
JOINT_FINE = (215, 220, 230)
POINT_FINE = (40, 170, 110)
SELECTED_COLOR = (255, 255, 255)
HEAD_COLOR = (30, 200, 90)
OBSTACLE_PALETTE = (
    (66, 112, 200),  # blue
    (0, 140, 130),  # teal
    (140, 70, 170),  # purple
    (220, 140, 20),  # amber
    (120, 85, 60),  # brown
    (80, 110, 125),  # slate
    (60, 70, 170),  # indigo
    (150, 160, 40),  # olive
)
"""Obstacle colours by index: distinct from each other, from the robot, and from red (a hit)."""
OBSTACLE_HIT = (230, 60, 60)
OBSTACLE_OPACITY = 0.5
CROWD_COLOR = (120, 128, 145)
CROWD_OPACITY = 0.28
"""A crowded scene's obstacles: one pale grey, so that dozens of them do not hide the robot."""
OBSTACLE_HIT_OPACITY = 0.65
MAX_OBSTACLE_LABELS = 20
"""Scenes with at most this many obstacles name each in 3D and colour each its own;
more are a crowd (the names are in the Problems tab)."""
OBSTACLE_LABEL_CHARS = 40
"""Longest obstacle name drawn in 3D (the whole name is in the Problems tab)."""


def obstacle_color(index: int, count: int = 0) -> tuple[int, int, int]:
    """The colour obstacle ``index`` of ``count`` is drawn in while the body is clear of it."""
    if count > MAX_OBSTACLE_LABELS:
        return CROWD_COLOR
    return OBSTACLE_PALETTE[index % len(OBSTACLE_PALETTE)]


def obstacle_opacity(count: int) -> float:
    """The opacity of a scene's ``count`` obstacles while the body is clear of them."""
    return CROWD_OPACITY if count > MAX_OBSTACLE_LABELS else OBSTACLE_OPACITY


def obstacle_corners(ob: object) -> np.ndarray | None:
    """Points (mm) whose bounding box is the obstacle's (None: a kind without one)."""
    if isinstance(ob, Sphere):
        return ob.center + np.array([[-1, -1, -1], [1, 1, 1]]) * ob.radius
    if isinstance(ob, Box):
        return ob.vertices()
    if isinstance(ob, Capsule):
        r = ob.radius
        return np.array([ob.a - r, ob.a + r, ob.b - r, ob.b + r])
    if isinstance(ob, MeshObstacle):
        return np.asarray(ob.mesh.bounds, dtype=float)
    return None


REGION_COLOR = (90, 170, 255)
ACTUAL_COLOR = (250, 150, 40)
REPLAY_COLOR = (150, 90, 230)
CONTACT_COLOR = (230, 30, 30)
DRUM_COLOR = (120, 125, 135)
MAX_LABELS = 120
"""Index labels drawn at most (every k-th point on longer paths)."""


def _unit_cylinder() -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=0.5, height=1.0, sections=18)


def _unit_sphere(subdivisions: int = 2) -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)


def quat_z_to(directions: np.ndarray) -> np.ndarray:
    """Quaternions (wxyz, (N, 4)) turning +Z onto each unit direction (N, 3)."""
    d = np.asarray(directions, dtype=float)
    q = np.column_stack([1.0 + d[:, 2], -d[:, 1], d[:, 0], np.zeros(len(d))])
    flip = q[:, 0] < 1e-9
    q[flip] = (0.0, 1.0, 0.0, 0.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """wxyz quaternion of a rotation matrix (3, 3)."""
    return viser.transforms.SO3.from_matrix(np.asarray(m, dtype=float)).wxyz


_STATUS_TABLE = np.array([STATUS_COLORS[code] for code in range(len(STATUS_COLORS))], np.uint8)


def _colors(status: np.ndarray, fine: tuple[int, int, int]) -> np.ndarray:
    """(n, 3) uint8 colours of statuses (FINE in ``fine``): one table lookup, not n."""
    table = _STATUS_TABLE.copy()
    table[FINE] = fine
    return table[np.asarray(status, dtype=np.intp).reshape(-1)]


@dataclasses.dataclass
class _Chunk:
    key: bytes
    handle: Any


class SceneView:
    """The scene nodes of one app: static ones per scene, dynamic ones per frame.

    Args:
        server: the viser server whose (shared) scene is drawn into.
        on_point_click: called with a path control point index and the clicking
            browser's client handle (None if unknown) when a point is clicked.
    """

    def __init__(
        self, server: viser.ViserServer, *, on_point_click: Callable[[int, Any], None]
    ) -> None:
        self.server = server
        self.api = server.scene
        self._on_point_click = on_point_click
        self._cyl = _unit_cylinder()
        self._sphere = _unit_sphere()
        self.nodes: dict[str, Any] = {}
        self._chunks: list[_Chunk] = []
        self._labels: list[Any] = []
        self._label_points = np.zeros((0, 3))
        self._path_shape: tuple[int, ...] = ()
        self._gizmo_point: int | None = None
        self._dragging = False
        self.gizmo: viser.TransformControlsHandle | None = None
        self.labels_visible = False
        self.region_visible = True
        self.scene: Scene | None = None
        self.min_point_radius = 0.0
        """Smallest control point radius (m): a few pixels on the camera that moved last."""

    # -- static nodes -------------------------------------------------------------------------

    def build(self, scene: Scene) -> None:
        """(Re)create every node for ``scene``: grid, base, drum, obstacles, snake."""
        for handle in list(self.nodes.values()) + [c.handle for c in self._chunks] + self._labels:
            handle.remove()
        if self.gizmo is not None:
            self.gizmo.remove()
            self.gizmo = None
        self.nodes, self._chunks, self._labels = {}, [], []
        self._path_shape, self._gizmo_point = (), None
        self.scene = scene
        self.api.set_up_direction("+z")
        self._add_ground(scene)
        self._add_base(scene)
        self._add_obstacles(scene)
        self._add_snake(scene)

    def _add_ground(self, scene: Scene) -> None:
        lo, hi = _bounds(scene)
        z = min(0.0, lo[2] - 50.0) * MM
        center = (lo + hi) / 2 * MM
        size = float(max(hi[0] - lo[0], hi[1] - lo[1]) * MM * 1.6 + 1.0)
        cell = 10.0 ** math.floor(math.log10(size / 30.0))  # 0.1 m cells on a few metres
        self.nodes["grid"] = self.api.add_grid(
            "/ground/grid",
            width=size,
            height=size,
            plane="xy",
            cell_size=cell,
            section_size=cell * 5.0,
            position=(float(center[0]), float(center[1]), z),
            shadow_opacity=0.15,
        )

    def _add_base(self, scene: Scene) -> None:
        robot = scene.robot
        base = robot.base
        frame = robot.initial_tail_frame(robot.base_points(scene.path[0]))
        origin = base.center if isinstance(base, DrumBase) else base.points[0]
        self.nodes["base_frame"] = self.api.add_frame(
            "/base/frame",
            wxyz=quat_from_matrix(frame),
            position=tuple(origin * MM),
            axes_length=0.15,
            axes_radius=0.006,
        )
        if isinstance(base, DrumBase):
            self._add_drum(base, robot.link_diameter)
        else:
            self._add_feeder(base.points, robot.link_diameter)

    def _add_drum(self, drum: DrumBase, diameter: float) -> None:
        rim = max(drum.radius - diameter / 2, drum.radius * 0.5)
        width = diameter * 1.6
        disc = trimesh.creation.annulus(r_min=rim * 0.82, r_max=rim, height=width, sections=64)
        hub = trimesh.creation.cylinder(radius=rim * 0.12, height=width * 1.4, sections=24)
        spokes = [
            trimesh.creation.box(
                extents=(rim * 1.64, diameter * 0.5, width * 0.5),
                transform=trimesh.transformations.rotation_matrix(a, (0, 0, 1)),
            )
            for a in np.arange(3) * math.pi / 3
        ]
        wheel = trimesh.util.concatenate([disc, hub, *spokes])
        assert isinstance(wheel, trimesh.Trimesh)  # concatenating meshes gives a mesh
        self._drum_axis_quat = quat_z_to(drum.axis[None])[0]
        self.nodes["drum"] = self.api.add_mesh_simple(
            "/base/drum",
            vertices=np.asarray(wheel.vertices) * MM,
            faces=np.asarray(wheel.faces),
            color=DRUM_COLOR,
            opacity=0.55,
            position=tuple(drum.center * MM),
            wxyz=self._drum_axis_quat,
            cast_shadow=False,
        )

    def _add_feeder(self, points: np.ndarray, diameter: float) -> None:
        parts = [
            trimesh.creation.cylinder(radius=diameter * 0.7, segment=[a, b], sections=16)
            for a, b in zip(points[:-1], points[1:], strict=True)
        ]
        guide = trimesh.util.concatenate(parts)
        assert isinstance(guide, trimesh.Trimesh)  # concatenating meshes gives a mesh
        self.nodes["feeder"] = self.api.add_mesh_simple(
            "/base/feeder",
            vertices=np.asarray(guide.vertices) * MM,
            faces=np.asarray(guide.faces),
            color=DRUM_COLOR,
            opacity=0.3,
            cast_shadow=False,
        )

    def _add_obstacles(self, scene: Scene) -> None:
        spheres = [o for o in scene.obstacles if isinstance(o, Sphere)]
        boxes = [o for o in scene.obstacles if isinstance(o, Box)]
        self._sphere_ids = [i for i, o in enumerate(scene.obstacles) if isinstance(o, Sphere)]
        self._box_ids = [i for i, o in enumerate(scene.obstacles) if isinstance(o, Box)]
        self._other_ids: list[int] = []
        if spheres:
            self.nodes["spheres"] = self.api.add_batched_meshes_simple(
                "/obstacles/spheres",
                vertices=np.asarray(self._sphere.vertices),
                faces=np.asarray(self._sphere.faces),
                batched_wxyzs=np.tile([1.0, 0, 0, 0], (len(spheres), 1)),
                batched_positions=np.array([s.center for s in spheres]) * MM,
                batched_scales=np.array([s.radius for s in spheres]) * MM,
                batched_colors=self._colors(self._sphere_ids, np.zeros(len(scene.obstacles), bool)),
                batched_opacities=np.full(len(spheres), obstacle_opacity(len(scene.obstacles))),
                opacity=1.0,
                cast_shadow=False,
            )
        if boxes:
            unit = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
            self.nodes["boxes"] = self.api.add_batched_meshes_simple(
                "/obstacles/boxes",
                vertices=np.asarray(unit.vertices),
                faces=np.asarray(unit.faces),
                batched_wxyzs=np.array([quat_from_matrix(b.rotation) for b in boxes]),
                batched_positions=np.array([b.center for b in boxes]) * MM,
                batched_scales=np.array([b.size for b in boxes]) * MM,
                batched_colors=self._colors(self._box_ids, np.zeros(len(scene.obstacles), bool)),
                batched_opacities=np.full(len(boxes), obstacle_opacity(len(scene.obstacles))),
                opacity=1.0,
                flat_shading=True,
                cast_shadow=False,
            )
        for i, ob in enumerate(scene.obstacles):
            mesh = _obstacle_mesh(ob)
            if mesh is None:
                continue
            self._other_ids.append(i)
            self.nodes[f"obstacle{i}"] = self.api.add_mesh_simple(
                f"/obstacles/other_{i}",
                vertices=np.asarray(mesh.vertices) * MM,
                faces=np.asarray(mesh.faces),
                color=obstacle_color(i, len(scene.obstacles)),
                opacity=obstacle_opacity(len(scene.obstacles)),
                cast_shadow=False,
            )
        self._obstacle_hit = np.zeros(len(scene.obstacles), bool)
        self._add_obstacle_labels(scene)

    def _add_obstacle_labels(self, scene: Scene) -> None:
        """Name each obstacle at its centre, in scenes with few enough of them."""
        if len(scene.obstacles) > MAX_OBSTACLE_LABELS:
            return
        for i, ob in enumerate(scene.obstacles):
            corners = obstacle_corners(ob)
            name = str(getattr(ob, "name", "") or "")[:OBSTACLE_LABEL_CHARS]
            if corners is None or not name:
                continue
            centre = 0.5 * (corners.min(axis=0) + corners.max(axis=0))
            self.nodes[f"obstacle_label{i}"] = self.api.add_label(
                f"/obstacles/labels/{i}", name, position=tuple(centre * MM), font_screen_scale=0.8
            )

    @staticmethod
    def _colors(ids: list[int], hit: np.ndarray) -> np.ndarray:
        """Per-instance colours of the obstacles ``ids``: their own, or red where hit."""
        return np.array(
            [OBSTACLE_HIT if hit[i] else obstacle_color(i, len(hit)) for i in ids], dtype=np.uint8
        )

    def _add_snake(self, scene: Scene) -> None:
        n = scene.robot.n_links
        d = scene.robot.link_diameter * MM
        self.nodes["links"] = self.api.add_batched_meshes_simple(
            "/snake/links",
            vertices=np.asarray(self._cyl.vertices),
            faces=np.asarray(self._cyl.faces),
            batched_wxyzs=np.tile([1.0, 0, 0, 0], (n, 1)),
            batched_positions=np.zeros((n, 3)),
            batched_scales=np.tile([d, d, scene.robot.link_length * MM], (n, 1)),
            batched_colors=STATUS_COLORS[FINE],
            lod="off",
        )
        self.nodes["joints"] = self.api.add_batched_meshes_simple(
            "/snake/joints",
            vertices=np.asarray(self._sphere.vertices),
            faces=np.asarray(self._sphere.faces),
            batched_wxyzs=np.tile([1.0, 0, 0, 0], (n + 1, 1)),
            batched_positions=np.zeros((n + 1, 3)),
            batched_scales=np.full(n + 1, d * 0.6),
            batched_colors=JOINT_FINE,
            lod="off",
        )
        self.nodes["spine"] = self.api.add_line_segments(
            "/snake/spine",  # the body's axis at a fixed screen width: seen at any zoom
            points=np.zeros((n, 2, 3)),
            colors=STATUS_COLORS[FINE],
            thickness=3.0,
            thickness_units="screen",
        )
        self.nodes["head"] = self.api.add_icosphere(
            "/snake/head", radius=d * 0.85, color=HEAD_COLOR, subdivisions=2
        )
        self.nodes["head_label"] = self.api.add_label(
            "/snake/head_label", "head", anchor="bottom-left", font_screen_scale=0.8
        )
        self.nodes["problem"] = self.api.add_label(
            "/path/problem", "", anchor="bottom-left", visible=False
        )

    # -- per-frame nodes ---------------------------------------------------------------------

    def show(
        self,
        frame: Frame,
        *,
        selected: int,
        handle: int | None = None,
        handle_id: int | None = None,
    ) -> None:
        """Draw one frame: the snake, the path, the region, statuses and the problem.

        ``handle`` is the point the gizmo sits on (the dragged one during a
        drag); the selected point by default. ``handle_id`` names that point
        across index shifts (:attr:`Snapshot.handle_id`); by default its index.
        """
        handle = selected if handle is None else handle
        point = handle if handle_id is None else handle_id
        self._show_snake(frame)
        self._show_path(frame, selected, handle, point)
        self._show_problem(frame)
        self.show_region(frame, selected=selected)

    def show_region(self, frame: Frame, *, selected: int) -> None:
        """Draw what depends on the safety region: its mesh, contacts and point colours."""
        self._show_region(frame.region)
        self._show_obstacles(frame.obstacle_hit)
        if "points" in self.nodes and len(frame.path) == len(
            self.nodes["points"].batched_positions
        ):
            self.nodes["points"].batched_colors = self._point_colors(frame, selected)

    def _show_snake(self, frame: Frame) -> None:
        if frame.joints is None or not np.isfinite(frame.joints).all():
            return
        joints = frame.joints * MM
        links, joint_nodes = self.nodes["links"], self.nodes["joints"]
        seg = np.diff(joints, axis=0)
        length = np.linalg.norm(seg, axis=1, keepdims=True)
        links.batched_positions = (joints[:-1] + joints[1:]) / 2
        links.batched_wxyzs = quat_z_to(seg / np.maximum(length, 1e-12))
        links.batched_colors = _colors(frame.link_status, STATUS_COLORS[FINE])
        joint_nodes.batched_positions = joints
        joint_nodes.batched_colors = _colors(frame.joint_status, JOINT_FINE)
        self.nodes["spine"].points = np.stack([joints[:-1], joints[1:]], axis=1)
        head = self.nodes["head"]
        head_radius = max(
            (self.scene.robot.link_diameter if self.scene else 40.0) * MM * 0.85,
            self.min_point_radius * 1.4,
        )
        if head.radius != head_radius:
            head.radius = head_radius
        head.position = tuple(joints[-1])
        self.nodes["head_label"].position = tuple(joints[-1])
        drum = self.nodes.get("drum")
        if drum is not None and self.scene is not None:
            base = self.scene.robot.base
            assert isinstance(base, DrumBase)
            spin = viser.transforms.SO3.exp(base.axis * frame.drum_rotation)
            drum.wxyz = spin.multiply(viser.transforms.SO3(self._drum_axis_quat)).wxyz

    def _show_path(self, frame: Frame, selected: int, handle: int, handle_id: int) -> None:
        path = frame.path * MM
        k = len(path)
        size = (self.scene.robot.link_diameter if self.scene else 40.0) * MM * 0.55
        size = max(size, self.min_point_radius)
        scales = np.full(k, size)
        if 0 <= selected < k:
            scales[selected] = size * 1.5
        colors = self._point_colors(frame, selected)
        if self._path_shape != path.shape:
            self._add_path_nodes(path, scales, colors)
        else:
            points = self.nodes["points"]
            points.batched_positions = path
            points.batched_scales = scales
            points.batched_colors = colors
            self.nodes["polyline"].points = np.stack([path[:-1], path[1:]], axis=1)
        self._show_labels(path)
        self._place_gizmo(path, handle, handle_id)

    @staticmethod
    def _point_colors(frame: Frame, selected: int) -> np.ndarray:
        status = frame.point_status
        colors = _colors(status, POINT_FINE)
        if 0 <= selected < len(status) and status[selected] == FINE:
            colors[selected] = SELECTED_COLOR
        return colors

    def _add_path_nodes(self, path: np.ndarray, scales: np.ndarray, colors: np.ndarray) -> None:
        k = len(path)
        points = self.api.add_batched_meshes_simple(
            "/path/points",
            vertices=np.asarray(self._sphere.vertices),
            faces=np.asarray(self._sphere.faces),
            batched_wxyzs=np.tile([1.0, 0, 0, 0], (k, 1)),
            batched_positions=path,
            batched_scales=scales,
            batched_colors=colors,
            lod="off",
        )
        points.on_click(self._clicked)
        self.nodes["points"] = points
        self.nodes["polyline"] = self.api.add_line_segments(
            "/path/polyline",
            points=np.stack([path[:-1], path[1:]], axis=1),
            colors=(30, 120, 80),
            thickness=2.0,
            thickness_units="screen",
        )
        self._path_shape = path.shape

    def _clicked(self, event: Any) -> None:
        index = event.instance_index
        if index is None:
            index = self._nearest_to_ray(event.ray_origin, event.ray_direction)
        if index is not None:
            self._on_point_click(int(index), getattr(event, "client", None))

    def _nearest_to_ray(
        self, origin: tuple[float, ...], direction: tuple[float, ...]
    ) -> int | None:
        points = self._label_points
        if not len(points):
            return None
        o, d = np.asarray(origin), np.asarray(direction)
        d = d / np.linalg.norm(d)
        rel = points - o
        dist = np.linalg.norm(rel - (rel @ d)[:, None] * d, axis=1)
        return int(np.argmin(dist))

    def _show_labels(self, path: np.ndarray) -> None:
        same = self._label_points.shape == path.shape and np.array_equal(self._label_points, path)
        self._label_points = path
        if not self.labels_visible:
            for label in self._labels:
                label.remove()
            self._labels = []
            return
        step = max(1, math.ceil(len(path) / MAX_LABELS))
        wanted = list(range(0, len(path), step))
        if same and len(self._labels) == len(wanted):
            return
        if len(self._labels) != len(wanted):
            for label in self._labels:
                label.remove()
            self._labels = [
                self.api.add_label(f"/path/labels/{i}", str(i), font_screen_scale=0.7)
                for i in wanted
            ]
        for label, i in zip(self._labels, wanted, strict=True):
            label.position = tuple(path[i])

    def _place_gizmo(self, path: np.ndarray, selected: int, point: int) -> None:
        # During a drag the hand holds the gizmo: it jumps only to another point, never
        # to the same point at a shifted index (a write then could overwrite a pose the
        # browser just sent, before its update is read).
        if not 1 <= selected < len(path):
            if self.gizmo is not None:
                self.gizmo.visible = False
            return
        if self.gizmo is None:
            return
        self.gizmo.visible = True
        if self._gizmo_point != point or not self._dragging:
            self.gizmo.position = tuple(path[selected])
        self._gizmo_point = point

    def set_dragging(self, dragging: bool) -> None:
        """While the user drags, the server leaves the gizmo where the user put it."""
        self._dragging = dragging

    def add_gizmo(self, on_update: Callable[[Any], Any]) -> viser.TransformControlsHandle:
        """The translation handle that follows the selected control point."""
        self.gizmo = self.api.add_transform_controls(
            "/path/handle",
            scale=110.0,
            fixed=True,
            disable_rotations=True,
            depth_test=False,
            line_width=3.0,
            translation_limits=((-1e4, 1e4), (-1e4, 1e4), (-1e4, 1e4)),
        )
        self.gizmo.on_update(on_update)
        return self.gizmo

    def _show_region(self, chunks: tuple[RegionChunk, ...]) -> None:
        if not self.region_visible:
            chunks = ()
        for i, chunk in enumerate(chunks):
            if i < len(self._chunks):
                if self._chunks[i].key != chunk.key:
                    handle = self._chunks[i].handle
                    handle.vertices = chunk.vertices * MM
                    handle.faces = chunk.faces
                    self._chunks[i].key = chunk.key
                continue
            handle = self.api.add_mesh_simple(
                f"/region/chunk_{i}",
                vertices=chunk.vertices * MM,
                faces=chunk.faces,
                color=REGION_COLOR,
                opacity=0.22,
                cast_shadow=False,
                receive_shadow=False,
            )
            self._chunks.append(_Chunk(chunk.key, handle))
        for extra in self._chunks[len(chunks) :]:
            extra.handle.remove()
        del self._chunks[len(chunks) :]

    def _show_obstacles(self, hit: np.ndarray) -> None:
        if np.array_equal(hit, self._obstacle_hit):
            return
        self._obstacle_hit = hit.copy()
        for key, ids in (("spheres", self._sphere_ids), ("boxes", self._box_ids)):
            node = self.nodes.get(key)
            if node is not None:
                node.batched_colors = self._colors(ids, hit)
                node.batched_opacities = np.where(
                    hit[ids], OBSTACLE_HIT_OPACITY, obstacle_opacity(len(hit))
                ).astype(np.float32)
        for i in self._other_ids:
            node = self.nodes[f"obstacle{i}"]
            node.color = OBSTACLE_HIT if hit[i] else obstacle_color(i, len(hit))
            node.opacity = OBSTACLE_HIT_OPACITY if hit[i] else obstacle_opacity(len(hit))

    def _show_problem(self, frame: Frame) -> None:
        label = self.nodes["problem"]
        if frame.valid or frame.problem is None:
            label.visible = False
            return
        point = frame.problem_point
        where = frame.path[point] if point is not None and point < len(frame.path) else None
        if where is None and frame.joints is not None:
            where = frame.joints[-1]
        if where is None:
            label.visible = False
            return
        label.text = "\u26a0 " + frame.problem
        label.position = tuple(where * MM)
        label.visible = True

    # -- the measured robot ------------------------------------------------------------------

    def show_actual(self, joints: np.ndarray | None) -> None:
        """Draw the actual snake (from measured cable lengths) beside the planned one.

        It is an orange wire cage a little wider than the body, so the planned
        snake stays visible inside it and any tracking error shows as an offset.
        """
        self._show_cage("actual", joints, ACTUAL_COLOR)

    def show_replay(self, joints: np.ndarray | None) -> None:
        """Draw a recorded run's body: a violet cage, as the actual snake's."""
        self._show_cage("replay", joints, REPLAY_COLOR)

    def show_contacts(self, points: np.ndarray | None) -> None:
        """Mark where the physical body touches obstacles: red balls (None or none hides them)."""
        node = self.nodes.get("contacts")
        if points is None or len(points) == 0:
            if node is not None:
                node.visible = False
            return
        pts = np.asarray(points, dtype=float).reshape(-1, 3) * MM
        size = (self.scene.robot.link_diameter if self.scene else 40.0) * MM * 0.35
        if node is None or len(node.batched_positions) != len(pts):
            if node is not None:
                node.remove()
            node = self.api.add_batched_meshes_simple(
                "/physics/contacts",
                vertices=np.asarray(self._sphere.vertices),
                faces=np.asarray(self._sphere.faces),
                batched_wxyzs=np.tile([1.0, 0, 0, 0], (len(pts), 1)),
                batched_positions=pts,
                batched_scales=np.full(len(pts), size),
                batched_colors=CONTACT_COLOR,
                cast_shadow=False,
            )
            self.nodes["contacts"] = node
            return
        node.batched_positions = pts
        node.visible = True

    def _show_cage(self, key: str, joints: np.ndarray | None, color: tuple[int, int, int]) -> None:
        node = self.nodes.get(key)
        if joints is None or not np.isfinite(joints).all():
            if node is not None:
                node.visible = False
            return
        pts = np.asarray(joints, dtype=float) * MM
        seg = np.diff(pts, axis=0)
        length = np.linalg.norm(seg, axis=1)
        d = (self.scene.robot.link_diameter if self.scene else 40.0) * MM * 1.4
        wxyzs = quat_z_to(seg / np.maximum(length, 1e-12)[:, None])
        scales = np.column_stack([np.full(len(seg), d), np.full(len(seg), d), length])
        mids = (pts[:-1] + pts[1:]) / 2
        if node is None or len(node.batched_positions) != len(seg):
            if node is not None:
                node.remove()
            node = self.api.add_batched_meshes_simple(
                f"/{key}/links",
                vertices=np.asarray(self._cyl.vertices),
                faces=np.asarray(self._cyl.faces),
                batched_wxyzs=wxyzs,
                batched_positions=mids,
                batched_scales=scales,
                batched_colors=color,
                wireframe=True,  # a cage around the planned body: both stay visible
                lod="off",
            )
            self.nodes[key] = node
            return
        node.batched_positions = mids
        node.batched_wxyzs = wxyzs
        node.batched_scales = scales
        node.visible = True


def _obstacle_mesh(ob: object) -> trimesh.Trimesh | None:
    """A display mesh for obstacles that are not instanced (capsules, meshes)."""
    if isinstance(ob, Capsule):
        axis = ob.b - ob.a
        height = float(np.linalg.norm(axis))
        mesh = trimesh.creation.capsule(height=height, radius=ob.radius, count=[16, 16])
        rot = np.eye(4)
        if height > 1e-9:
            rot[:3, :3] = viser.transforms.SO3(quat_z_to((axis / height)[None])[0]).as_matrix()
        rot[:3, 3] = (ob.a + ob.b) / 2.0  # trimesh's capsule is centred on the origin
        mesh.apply_transform(rot)
        return mesh
    if isinstance(ob, MeshObstacle):
        return ob.mesh
    return None


def _bounds(scene: Scene, *, obstacles: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds (mm) of the path, the base and (optionally) the obstacles."""
    robot = scene.robot
    pts = [scene.path, robot.base_points(scene.path[0])]
    if isinstance(robot.base, DrumBase):
        pts.append(robot.base.center[None] + np.array([[0, 0, -1], [0, 0, 1]]) * robot.base.radius)
    for ob in scene.obstacles if obstacles else ():
        if isinstance(ob, Sphere):
            pts.append(np.array([ob.center - ob.radius, ob.center + ob.radius]))
        elif isinstance(ob, Box):
            pts.append(ob.vertices())
        elif isinstance(ob, Capsule):
            ends = np.array([ob.a, ob.b])
            pts += [ends - ob.radius, ends + ob.radius]
        elif isinstance(ob, MeshObstacle):
            pts.append(np.asarray(ob.mesh.bounds))
    allp = np.vstack(pts)
    return allp.min(axis=0), allp.max(axis=0)
