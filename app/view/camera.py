"""Per-browser cameras: framing in the part of the view the control panel leaves free.

viser's control panel (``control_width="large"``) floats in the top-right
corner of the canvas: 24 em of 16 px plus the dock's 15 px pad (viser 1.1.1's
``controlWidth.ts`` and ``dock/types.ts``), and it is usually as tall as the
canvas. Framing therefore fits the scene into the rectangle left of it. The
framing is exact for a pinhole camera: for a fixed viewing direction, "every
point projects inside the rectangle" is a set of linear inequalities in the
camera position, and the closest camera satisfying them has a closed form
(:func:`frame_points`).

viser tells the server a browser's canvas size in device pixels only, not
where the panel is nor the pixel ratio. Each browser therefore runs a small
script (:data:`VIEW_GEOMETRY_JS`, sent with viser's ``RunJavascriptMessage``
to that browser alone) that reports its canvas size and the control panel's
rectangle in CSS pixels (the panel is the element viser tags
``data-testid="floating-panel"``) into a hidden per-browser text field,
whenever they change; :func:`parse_view_geometry` treats that text as
hostile input. Framing uses the reported rectangle. Until a browser has
reported (or with another viser, whose DOM the script does not find), the
panel's share of the width is estimated (one device pixel per CSS pixel
below 2600 px, two above) and never taken below :data:`MIN_COVERED`.

Camera moves are per client (``client.camera``); the scene nodes are shared,
so the one thing that follows a camera for everyone is the control points'
minimum size (:meth:`Cameras.point_radius`): it comes from the camera that
moved last.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

PANEL_CSS_PX = 24 * 16 + 15
"""CSS pixels the control panel covers at the right edge (width + the dock's pad)."""
MIN_COVERED = 0.3
"""The panel's share of the canvas width is assumed at least this (HiDPI guesses)."""
MAX_COVERED = 0.75
"""On a narrow canvas the panel covers most of it; keep this much free for the scene."""
MARGIN = 0.04
"""Free border kept inside the uncovered rectangle (fraction of the canvas)."""
MIN_POINT_PX = 4.0
"""Smallest on-screen radius of a control point (CSS pixels)."""
DEFAULT_BACK = np.array([0.25, -1.0, 0.45]) / np.linalg.norm([0.25, -1.0, 0.45])
"""Direction from the scene to a fresh camera: in front, a little right and above."""
UP = np.array([0.0, 0.0, 1.0])
HYSTERESIS = 0.4
"""The point size follows a camera once it asks for 2**0.4 (32 %) more or less."""


@dataclasses.dataclass(frozen=True)
class Viewport:
    """A rectangle of the canvas as fractions: x from the left, y from the top, both 0..1."""

    x0: float
    x1: float
    y0: float
    y1: float

    def __post_init__(self) -> None:
        if not (0.0 <= self.x0 < self.x1 <= 1.0 and 0.0 <= self.y0 < self.y1 <= 1.0):
            raise ValueError(f"viewport {self} is not a rectangle inside the canvas")

    @property
    def area(self) -> float:
        """The share of the canvas it covers."""
        return (self.x1 - self.x0) * (self.y1 - self.y0)

    def shrunk(self, margin: float) -> Viewport:
        """The rectangle with ``margin`` (fraction of the canvas) taken off every side."""
        mx = min(margin, (self.x1 - self.x0) / 4)
        my = min(margin, (self.y1 - self.y0) / 4)
        return Viewport(self.x0 + mx, self.x1 - mx, self.y0 + my, self.y1 - my)


VIEW_GEOMETRY_JS = """
(() => {
  const field = %(field)s;
  let last = "";
  let ticks = 0;
  const report = () => {
    const viewer = window.__viserMutable;
    if (!viewer || typeof viewer.sendMessage !== "function" || !viewer.canvas) return;
    const c = viewer.canvas.getBoundingClientRect();
    const panel = document.querySelector('[data-testid="floating-panel"]');
    const v = [c.width, c.height];
    if (panel) {
      const r = panel.getBoundingClientRect();
      v.push(r.left - c.left, r.top - c.top, r.right - c.left, r.bottom - c.top);
    }
    const text = JSON.stringify(v.map((x) => Math.round(x)));
    // Unchanged, it is sent again every 2 s: a report lost while the socket reconnected or
    // refused while the page was laying out is not final (the server ignores repeats).
    ticks = (ticks + 1) %% 4;
    if (text === last && ticks !== 0) return;
    last = text;
    viewer.sendMessage({ type: "GuiUpdateMessage", uuid: field, updates: { value: text } });
  };
  report();
  setInterval(report, 500);
})();
"""
"""Reports ``[canvas w, canvas h, panel left, top, right, bottom]`` (CSS px, canvas-relative)."""
MAX_GEOMETRY_CHARS = 200
"""A geometry report is a short JSON list; anything longer is refused unread."""
MAX_CSS_PX = 100_000.0
"""Largest canvas or panel coordinate accepted from a browser (CSS px)."""


@dataclasses.dataclass(frozen=True)
class ViewGeometry:
    """What a browser reported of its view: the canvas and the control panel (CSS px).

    Attributes:
        width: canvas width.
        height: canvas height.
        panel: ``(left, top, right, bottom)`` of the control panel relative to the
            canvas' top-left corner, or None when it has none.
    """

    width: float
    height: float
    panel: tuple[float, float, float, float] | None

    def uncovered(self) -> Viewport:
        """The larger free rectangle: left of the panel, or below it (a minimised panel)."""
        if self.panel is None:
            return Viewport(0.0, 1.0, 0.0, 1.0)
        left, top, right, bottom = self.panel
        x0, x1 = np.clip([left / self.width, right / self.width], 0.0, 1.0)
        y0, y1 = np.clip([top / self.height, bottom / self.height], 0.0, 1.0)
        if x1 <= x0 or y1 <= y0:  # the panel is off the canvas
            return Viewport(0.0, 1.0, 0.0, 1.0)
        keep = 1.0 - MAX_COVERED
        beside = Viewport(0.0, float(max(x0, keep)), 0.0, 1.0)
        below = Viewport(0.0, 1.0, float(min(y1, 1.0 - keep)), 1.0)
        return beside if beside.area >= below.area else below


def parse_view_geometry(text: object) -> ViewGeometry | None:
    """A browser's geometry report, or None when it is not a well-formed one (hostile input)."""
    if not isinstance(text, str) or not 0 < len(text) <= MAX_GEOMETRY_CHARS:
        return None
    try:
        values = json.loads(text)
    except ValueError:
        return None
    if not isinstance(values, list) or len(values) not in (2, 6):
        return None
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return None
    numbers = [float(v) for v in values]
    if not all(math.isfinite(v) and abs(v) <= MAX_CSS_PX for v in numbers):
        return None
    width, height = numbers[0], numbers[1]
    if width < 1.0 or height < 1.0:
        return None
    panel = None
    if len(numbers) == 6:
        left, top, right, bottom = numbers[2:]
        if right <= left or bottom <= top:
            return None
        panel = (left, top, right, bottom)
    return ViewGeometry(width, height, panel)


def css_width(image_width: int) -> float:
    """The canvas width in CSS pixels, guessed from its device pixels (see the module doc)."""
    return image_width / (2.0 if image_width > 2600 else 1.0)


def uncovered_viewport(image_width: int, image_height: int) -> Viewport:
    """The part of a canvas ``image_width`` x ``image_height`` (device px) the panel leaves free."""
    del image_height  # the panel is assumed as tall as the canvas
    if image_width <= 0:
        return Viewport(0.0, 1.0 - MIN_COVERED, 0.0, 1.0)
    covered = float(np.clip(PANEL_CSS_PX / css_width(image_width), MIN_COVERED, MAX_COVERED))
    return Viewport(0.0, 1.0 - covered, 0.0, 1.0)


def basis(back: np.ndarray, up: np.ndarray = UP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Screen right, screen up and forward of a camera looking along ``-back`` with ``up``."""
    forward = -np.asarray(back, dtype=float)
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-6:  # looking straight along up: any right will do
        right = np.cross(forward, [0.0, 1.0, 0.0])
    right = right / np.linalg.norm(right)
    return right, np.cross(right, forward), forward


def project(
    points: np.ndarray,
    *,
    position: np.ndarray,
    look_at: np.ndarray,
    fov: float,
    aspect: float,
    up: np.ndarray = UP,
) -> tuple[np.ndarray, np.ndarray]:
    """Canvas fractions ``(N, 2)`` (x from the left, y from the top) and depths ``(N,)``.

    The pinhole projection three.js uses: vertical field of view ``fov``
    (radians), width / height ``aspect``.
    """
    right, upv, forward = basis(np.asarray(position) - np.asarray(look_at), up)
    rel = np.asarray(points, dtype=float).reshape(-1, 3) - np.asarray(position, dtype=float)
    depth = rel @ forward
    ty = math.tan(fov / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        ndc_x = (rel @ right) / (depth * ty * aspect)
        ndc_y = (rel @ upv) / (depth * ty)
    return np.column_stack([(ndc_x + 1) / 2, (1 - ndc_y) / 2]), depth


def frame_points(
    points: np.ndarray,
    *,
    back: np.ndarray,
    fov: float,
    aspect: float,
    viewport: Viewport,
    up: np.ndarray = UP,
    min_depth: float = 0.05,
) -> tuple[np.ndarray, np.ndarray]:
    """The closest camera looking along ``-back`` that shows every point inside ``viewport``.

    In the camera's basis (right r, up u, forward f) a point p and a camera
    c project to ``x = (p_r - c_r) / ((p_f - c_f) tx)``; x lies in
    ``[lo, hi]`` exactly when ``p_r - hi tx p_f + hi tx c_f <= c_r <=
    p_r - lo tx p_f + lo tx c_f``. For all points at once an interval of
    ``c_r`` exists while ``c_f`` is at most ``(min(p_r - lo tx p_f) -
    max(p_r - hi tx p_f)) / ((hi - lo) tx)``; the same holds for y. The
    camera takes the largest such ``c_f`` (the closest one), keeps every
    point ``min_depth`` in front, and sits in the middle of both intervals.

    Returns:
        ``(position, look_at)``; look_at lies on the view axis at the points' mean depth.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if not len(pts) or not np.isfinite(pts).all():
        raise ValueError("framing needs at least one finite point")
    right, upv, forward = basis(back, up)
    pr, pu, pf = pts @ right, pts @ upv, pts @ forward
    ty = math.tan(fov / 2)
    tx = ty * aspect
    lx, hx = 2 * viewport.x0 - 1, 2 * viewport.x1 - 1
    ly, hy = 1 - 2 * viewport.y1, 1 - 2 * viewport.y0

    def bound(p: np.ndarray, t: float, lo: float, hi: float) -> float:
        return float(np.min(p - lo * t * pf) - np.max(p - hi * t * pf)) / ((hi - lo) * t)

    cf = min(bound(pr, tx, lx, hx), bound(pu, ty, ly, hy), float(pf.min()) - min_depth)

    def middle(p: np.ndarray, t: float, lo: float, hi: float) -> float:
        low = float(np.max(p - hi * t * pf)) + hi * t * cf
        high = float(np.min(p - lo * t * pf)) + lo * t * cf
        return (low + high) / 2

    cr, cu = middle(pr, tx, lx, hx), middle(pu, ty, ly, hy)
    position = cr * right + cu * upv + cf * forward
    look_at = position + forward * max(float(pf.mean()) - cf, min_depth)
    return position, look_at


def with_radius(points: np.ndarray, center: np.ndarray, radius: float) -> np.ndarray:
    """``points`` and the six points ``radius`` from ``center`` along the axes (a minimum frame)."""
    offsets = np.vstack([np.eye(3), -np.eye(3)]) * radius
    return np.vstack([np.asarray(points, dtype=float).reshape(-1, 3), center + offsets])


def view_back(camera: Any) -> np.ndarray:
    """A camera's direction from its look-at point to itself (the default if degenerate)."""
    back = np.asarray(camera.position, dtype=float) - np.asarray(camera.look_at, dtype=float)
    norm = float(np.linalg.norm(back))
    if not math.isfinite(norm) or norm < 1e-9 or abs(back @ UP) > 0.999 * norm:
        return DEFAULT_BACK
    return back / norm


def px_size(camera: Any, depth: float, *, css_height: float | None = None) -> float:
    """World size of one CSS pixel at ``depth`` in front of a client camera (0 if unknown).

    ``css_height`` is the canvas height the browser reported; without it the
    height is estimated from the device pixels (see the module doc).
    """
    height = css_height
    if height is None:
        height = (
            float(camera.image_height)
            * css_width(camera.image_width)
            / max(float(camera.image_width), 1.0)
        )
    if height <= 0 or not math.isfinite(depth) or depth <= 0:
        return 0.0
    return 2 * depth * math.tan(float(camera.fov) / 2) / height


class Cameras:
    """Framing, "follow the head" and the points' minimum size, per connected browser.

    Args:
        server: the viser server.
        on_point_radius: called with a new minimum control point radius (world
            units) when the camera that moved last asks for another one.
    """

    def __init__(self, server: Any, *, on_point_radius: Callable[[float], None]) -> None:
        self.server = server
        self._on_point_radius = on_point_radius
        self._lock = threading.Lock()
        self._following: dict[int, np.ndarray | None] = {}
        self._geometry: dict[int, ViewGeometry] = {}
        # Per browser: where the app last framed its camera (position, look_at) and for
        # which free part of its canvas.
        self._framed: dict[int, tuple[np.ndarray, Viewport]] = {}
        self.point_radius = 0.0

    # -- what each browser reported of its view -----------------------------------------

    def report_geometry(self, client_id: int, text: object, *, camera: Any = None) -> bool:
        """A browser's geometry report; True when the browser should be framed again.

        That is its first well-formed report, or one whose free part differs from
        the one its camera was last framed for while ``camera`` is still where
        that framing put it (the panel settled after the first report; a person
        who has turned the view since keeps it).
        """
        geometry = parse_view_geometry(text)
        if geometry is None:
            return False
        with self._lock:
            first = client_id not in self._geometry
            self._geometry[client_id] = geometry
            framed = self._framed.get(client_id)
        if first:
            return True
        if framed is None or camera is None or framed[1] == geometry.uncovered():
            return False
        try:
            here = np.concatenate([np.asarray(camera.position), np.asarray(camera.look_at)])
        except Exception:
            return False
        return bool(np.allclose(here, framed[0], rtol=0.0, atol=1e-4))  # 0.1 mm: a round trip

    def framed_back(self, client_id: int) -> np.ndarray | None:
        """The direction the app last framed ``client_id`` from (None: never framed).

        A browser's own first camera can reach the server after the app's first
        framing; a reframe for the browser's geometry report keeps the app's
        direction instead of taking that one, so every new view is the same.
        """
        with self._lock:
            framed = self._framed.get(client_id)
        if framed is None:
            return None
        back = framed[0][:3] - framed[0][3:]
        norm = float(np.linalg.norm(back))
        return back / norm if norm > 0 else None

    def geometry(self, client_id: int | None) -> ViewGeometry | None:
        """What ``client_id`` last reported (None: nothing yet)."""
        with self._lock:
            return None if client_id is None else self._geometry.get(client_id)

    def viewport(self, client: Any) -> Viewport:
        """The part of ``client``'s canvas the panel leaves free: reported, else estimated."""
        geometry = self.geometry(_client_id(client))
        if geometry is not None:
            return geometry.uncovered()
        camera = client.camera
        return uncovered_viewport(int(camera.image_width), int(camera.image_height))

    def px_size(self, client: Any, depth: float) -> float:
        """World size of one of ``client``'s CSS pixels at ``depth`` (0 if unknown)."""
        geometry = self.geometry(_client_id(client))
        css_height = None if geometry is None else geometry.height
        return px_size(client.camera, depth, css_height=css_height)

    def forget(self, client_id: int) -> None:
        """A browser left."""
        with self._lock:
            self._geometry.pop(client_id, None)
            self._framed.pop(client_id, None)
            self._following.pop(client_id, None)

    # -- framing -------------------------------------------------------------------------

    def framing(
        self, client: Any, points: np.ndarray, *, back: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The (position, look_at) :meth:`frame` would give ``client``'s camera (nothing moves)."""
        camera = client.camera
        width, height = int(camera.image_width), int(camera.image_height)
        aspect = width / height if width > 0 and height > 0 else 1.6
        fov = float(camera.fov) if float(camera.fov) > 0 else math.radians(50)
        viewport = self.viewport(client).shrunk(MARGIN)
        direction = view_back(camera) if back is None else back
        return frame_points(points, back=direction, fov=fov, aspect=aspect, viewport=viewport)

    def frame(self, client: Any, points: np.ndarray, *, back: np.ndarray | None = None) -> None:
        """Turn ``client``'s camera so that ``points`` (world units) fill its uncovered part."""
        camera = client.camera
        position, look_at = self.framing(client, points, back=back)
        extent = float(np.ptp(np.asarray(points).reshape(-1, 3), axis=0).max())
        with client.atomic():
            camera.up_direction = tuple(UP)
            camera.position = tuple(position)  # this moves look_at along: set it after
            camera.look_at = tuple(look_at)
            camera.far = max(100.0, extent * 20)
        cid = _client_id(client)
        if cid is not None:
            placed = np.concatenate([np.asarray(position, float), np.asarray(look_at, float)])
            framed_for = self.viewport(client)
            with self._lock:
                self._framed[cid] = (placed, framed_for)
        self.camera_moved(camera)

    def frame_everyone(self, points: np.ndarray, *, back: np.ndarray | None = None) -> None:
        """Frame ``points`` in every connected browser (a new scene)."""
        for client in list(self.server.get_clients().values()):
            self._try(lambda c=client: self.frame(c, points, back=back))

    def keep_in_view(self, point: np.ndarray, frame_all: Callable[[Any], None]) -> None:
        """Reframe (``frame_all``) every browser whose uncovered part does not show ``point``."""
        for client in list(self.server.get_clients().values()):
            camera = client.camera
            try:
                width, height = int(camera.image_width), int(camera.image_height)
                if width <= 0 or height <= 0:
                    continue
                (xy,), (depth,) = project(
                    point,
                    position=camera.position,
                    look_at=camera.look_at,
                    fov=float(camera.fov),
                    aspect=width / height,
                )
            except Exception:
                continue
            vp = self.viewport(client)
            inside = depth > 0 and vp.x0 <= xy[0] <= vp.x1 and vp.y0 <= xy[1] <= vp.y1
            if not inside:
                self._try(lambda c=client: frame_all(c))

    # -- following the head ----------------------------------------------------------------

    def set_following(self, client_id: int, on: bool, *, head: np.ndarray | None = None) -> None:
        """Start or stop moving ``client_id``'s camera along with the head (now at ``head``)."""
        with self._lock:
            if on:
                self._following[client_id] = None if head is None else np.array(head, float)
            else:
                self._following.pop(client_id, None)

    def following(self, client_id: int) -> bool:
        with self._lock:
            return client_id in self._following

    def head_moved(self, head: np.ndarray) -> None:
        """Shift every following camera by the head's move since the last call (world units)."""
        clients = self.server.get_clients()
        with self._lock:
            moves = []
            for cid, last in list(self._following.items()):
                if cid not in clients:
                    del self._following[cid]
                    continue
                self._following[cid] = np.array(head, dtype=float)
                if last is not None and not np.allclose(last, head):
                    moves.append((clients[cid], head - last))
        for client, delta in moves:
            camera = client.camera
            self._try(lambda c=camera, d=delta: setattr(c, "position", c.position + d))

    # -- the control points' minimum size --------------------------------------------------

    def camera_moved(self, camera: Any) -> None:
        """A camera moved: the control points keep :data:`MIN_POINT_PX` on its screen."""
        try:
            depth = float(np.linalg.norm(np.asarray(camera.look_at) - np.asarray(camera.position)))
            client = getattr(camera, "client", None)
            geometry = self.geometry(_client_id(client))
            css_height = None if geometry is None else geometry.height
            size = px_size(camera, depth, css_height=css_height) * MIN_POINT_PX
        except Exception:
            return
        if size <= 0:
            return
        if self.point_radius > 0 and abs(math.log2(size / self.point_radius)) < HYSTERESIS:
            return  # a small zoom (or two browsers' cameras near the same scale): no redraw
        radius = 2.0 ** (round(math.log2(size) * 4) / 4)  # steps of 19 %: few redraws on a zoom
        if radius != self.point_radius:
            self.point_radius = radius
            self._on_point_radius(radius)

    def connect(self, client: Any, frame_all: Callable[[Any, np.ndarray], None]) -> None:
        """A browser connected: frame the scene for it and size the points for its camera."""
        client.camera.on_update(self.camera_moved)
        self._try(lambda: frame_all(client, DEFAULT_BACK))  # a new view: the default direction

    @staticmethod
    def _try(action: Callable[[], object]) -> None:
        # A browser that left mid-way, or a degenerate camera: keep going.
        with contextlib.suppress(Exception):
            action()


def _client_id(client: Any) -> int | None:
    """A client's id (None for a stand-in without one)."""
    cid = getattr(client, "client_id", None)
    return cid if isinstance(cid, int) else None


__all__ = [
    "Cameras",
    "VIEW_GEOMETRY_JS",
    "ViewGeometry",
    "Viewport",
    "basis",
    "frame_points",
    "parse_view_geometry",
    "project",
    "uncovered_viewport",
    "with_radius",
]
