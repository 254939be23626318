"""What the app's tests share: polling, the served app, the browser and what it shows.

One copy of each helper the ``test_app_*`` files use, so that a wait's deadline or the way a
page is opened is the same in every file. The browser helpers drive Debian's Chromium through
Playwright's sync API; the scene is read from the client's scene tree
(``window.__viserSceneTree.getState()``: node name -> ``{message: {props}}``, where batched
positions are Float32Arrays) and three.js objects from ``window.__viserMutable``.
"""

from __future__ import annotations

import asyncio
import inspect
import os
import pathlib
import time
import types
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
import viser

from scdm import Scene
from scdm.hardware import Controller, ControllerTrajectory, RunRecorder, SteppedClock
from scdm_app import App
from scdm_app._units import MM
from scdm_app.robot.live import LiveLoop
from scdm_app.server import viser_compat as compat
from scdm_app.server.ordered import InOrder, Pose
from scdm_app.server.origin import make_server
from scdm_app.view.lighting import configure_lighting

CHROMIUM = pathlib.Path("/usr/bin/chromium")
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
TIMEOUT_MS = 60_000
"""How long a browser wait may take (ms): software rendering on a loaded machine is slow."""
VIEWPORT = {"width": 1000, "height": 700}


def wait_for(
    predicate: Callable[[], bool], timeout: float = 20.0, *, interval: float = 0.05
) -> bool:
    """Poll ``predicate`` until it holds or ``timeout`` seconds pass.

    Args:
        predicate: The condition; called every ``interval`` seconds.
        timeout: The deadline (s). A loaded machine makes a test slower, not wrong.
        interval: Seconds between two calls.

    Returns:
        Whether the predicate held, asked once more at the deadline (a condition that came
        true during the last sleep counts).
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return predicate()


def play_to_end(
    controller: Controller,
    trajectory: ControllerTrajectory,
    *,
    recorder: RunRecorder | None = None,
    timeout: float = 60.0,
) -> None:
    """Connect ``controller``, play ``trajectory`` on it (recorded to ``recorder`` if given)
    and wait until the run has finished (the test fails if it ends otherwise)."""
    if recorder is not None:
        controller.record_to(recorder)
    controller.connect()
    controller.load(trajectory)
    controller.start()
    status = controller.wait(timeout)
    assert status.state == "finished", (status.state, status.reason)


def run_until(clock: SteppedClock, done: Callable[[], bool], *, limit: float = 30.0,
              step: float = 0.02) -> bool:  # fmt: skip
    """Advance a stepped clock one period at a time until ``done()`` or ``limit`` seconds.

    For what the paced loop does in its own time (the robot moving, braking, resting).
    """
    end = clock.now() + limit
    while not done():
        if clock.now() >= end:
            return False
        clock.advance(step)
    return True


def pace_until(
    clock: SteppedClock | None, done: Callable[[], bool], *, timeout: float = 30.0
) -> bool:
    """Wait ``timeout`` wall seconds for ``done()``, letting a stepped clock's loop run a
    period between looks (what other threads build, e.g. a new path's follower, is taken
    at a period). Without a clock, :func:`wait_for`."""
    if clock is None:
        return wait_for(done, timeout)
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() >= deadline:
            return done()
        clock.advance(0.02)
        time.sleep(0.005)
    return True


def loop_of(app: App) -> LiveLoop:
    """The app's running Live loop (the test fails if Live is off)."""
    loop = app.device.live_loop
    assert loop is not None
    return loop


def open_app(
    server: viser.ViserServer,
    scene: Scene,
    idle: float = 60.0,
    *,
    clock: SteppedClock | None = None,
) -> App:
    """An app on ``server`` showing ``scene``, once its first computation is done.

    Args:
        server: The viser server the app draws on.
        scene: The scene it opens.
        idle: Seconds the first computation may take.
        clock: The app's own timers run on this virtual clock (``App(clock=)``).

    Returns:
        The app; the caller closes it.
    """
    app = App(server, scene, clock=clock)
    assert app.wait_idle(idle)
    return app


def plainly_lit(server: viser.ViserServer) -> viser.ViserServer:
    """Light ``server``'s scene as ``scdm-app --lighting plain`` does (no map, no shadows).

    Headless Chromium renders in software, where prefiltering the environment map
    takes some 10 CPU-seconds of both cores for every page opened (clicks wait behind
    it) and the shadow maps some 40 % of every frame. What the tests check (the scene
    tree, the panels, what is drawn where) does not depend on the lighting.
    """
    configure_lighting(server, "plain")
    return server


@contextmanager
def local_server(*, origin_checked: bool = False) -> Iterator[viser.ViserServer]:
    """A viser server on a free loopback port, stopped on exit.

    Args:
        origin_checked: Serve as ``scdm-app`` does, admitting websockets from its own
            origin only (:func:`scdm_app.server.origin.make_server`); else a plain viser server.

    Yields:
        The running server, lit plainly (:func:`plainly_lit`).
    """
    if origin_checked:
        server = make_server(host="127.0.0.1", port=0)
    else:
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    plainly_lit(server)
    try:
        yield server
    finally:
        server.stop()


@contextmanager
def serve(
    scene: Scene,
    *,
    origin_checked: bool = True,
    idle: float = 60.0,
    record_dir: pathlib.Path | None = None,
    clock: SteppedClock | None = None,
) -> Iterator[App]:
    """An app showing ``scene`` on its own loopback server; closed and stopped on exit.

    Args:
        scene: The scene the app opens.
        origin_checked: As :func:`local_server`; by default as ``scdm-app`` serves.
        idle: Seconds the first computation may take.
        record_dir: As ``scdm-app --record-dir``.
        clock: The app's own timers run on this virtual clock (``App(clock=)``).

    Yields:
        The app, idle.
    """
    with local_server(origin_checked=origin_checked) as server:
        app = App(server, scene, record_dir=record_dir, clock=clock)
        try:
            assert app.wait_idle(idle)
            yield app
        finally:
            app.close()


def valued_inputs(app: App) -> dict[str, Any]:
    """The app's GUI inputs by uuid, buttons left out (they hold no value)."""
    inputs = compat.input_handles(app.server.gui)
    return {uuid: handle for uuid, handle in inputs.items() if not compat.is_button(handle)}


def app_state(app: App) -> dict[str, object]:
    """What a test may leave changed in an app, as plain comparable values.

    Every GUI input's label and value (buttons have none), the editor's path,
    head, selection and history, the open scene, the device link and Live, a
    route candidate and the notifications. :class:`SharedApp` compares it with
    the fresh app's after each reset, so a test that leaves the app in a state
    the reset does not restore fails loudly instead of leaking into the next.
    """
    with app.lock:
        editor = app.editor
        state: dict[str, object] = {
            f"gui {uuid} ({getattr(handle, 'label', '')})": repr(handle.value)
            for uuid, handle in valued_inputs(app).items()
        }
        state.update(
            {
                "scene": app.scene.name,
                "path": editor.path.tobytes(),
                "head": editor.head,
                "selected": editor.selected,
                "undo, redo, dragging": (editor.can_undo, editor.can_redo, editor.in_gesture),
            }
        )
        state["route candidate"] = app.candidate is not None
    with app.robot.lock:
        robot = app.robot
        state["controller, live, holder"] = (robot.controller, robot.live, robot.holder_id)
    state["notices"] = tuple(app.panels.notices)
    return state


class SharedApp:
    """One app on one server for a whole test module, reset to as it opened before each test.

    Building an app, planning its scene and judging its first send costs
    about 0.7 s of CPU; a module's tests share one instead. :meth:`fresh`
    puts it back: the link closed (Live with it), the GUI inputs at their
    first values, the scene opened anew (a new editor: path, history,
    selection, drags), notifications cleared; then it checks
    :func:`app_state` against the state it opened in.

    Args:
        app: the app as it opened, idle.
        scene: the scene it opened (opened again by each reset).
    """

    def __init__(self, app: App, scene: Scene) -> None:
        self.app, self.scene = app, scene
        self._first = app_state(app)
        self._inputs = {uuid: handle.value for uuid, handle in valued_inputs(app).items()}
        self._used = False

    def fresh(self) -> App:
        """The app as it opened (the first call returns it untouched)."""
        if self._used:
            self._reset()
        self._used = True
        return self.app

    def _reset(self) -> None:
        app = self.app
        app.device.disconnect()
        app.discard_candidate()
        inputs = valued_inputs(app)
        for uuid, value in self._inputs.items():
            handle = inputs.get(uuid)
            if handle is not None and repr(handle.value) != repr(value):
                handle.value = value  # as the server sets it: its callbacks run
        assert app.open_scene(self.scene)
        assert app.wait_idle(60)
        app.panels.notices.clear()
        now = app_state(app)
        left = sorted(
            k for k in self._first.keys() | now.keys() if now.get(k) != self._first.get(k)
        )
        assert not left, f"the shared app's reset did not restore: {left}"


@contextmanager
def shared_app(scene: Scene, *, origin_checked: bool = False) -> Iterator[SharedApp]:
    """A :class:`SharedApp` showing ``scene`` on its own loopback server (:func:`serve`)."""
    with serve(scene, origin_checked=origin_checked) as app:
        yield SharedApp(app, scene)


def recorded_moves(app: App) -> list[tuple[int, np.ndarray]]:
    """Every move_point request from now on (the panels call the app's, so wrap it).

    The wrapper is an attribute of the instance: ``del app.move_point`` takes it away.
    """
    calls: list[tuple[int, np.ndarray]] = []
    real = app.move_point

    def move_point(index: int, point_mm: np.ndarray, *, client: Any | None = None) -> None:
        calls.append((index, np.array(point_mm, dtype=float)))
        real(index, point_mm, client=client)

    app.move_point = move_point  # type: ignore[method-assign]
    return calls


def connect_simulated(app: App) -> None:
    """Connect ``app`` to the simulated controller as the server would (no browser holds it)."""
    device = app.device
    device.mode.value = "simulated"
    for cb in list(device.connect._impl.update_cb):
        cb(types.SimpleNamespace(target=device.connect, client=None, client_id=None))
    assert device.robot.controller is not None


@contextmanager
def simulated_live(scene: Scene, owner: int, *, clock: SteppedClock | None = None) -> Iterator[App]:
    """An app on a plain server, connected to the simulated controller, Live held by ``owner``.

    Args:
        scene: The scene the app opens.
        owner: The client id that holds Live control.
        clock: Run the app on this stepped clock (the test moves it), not the wall
            clock: the simulated controller's periods (Live's first then waits for
            it) and the app's own timers (``App(clock=)``).

    Yields:
        The app with Live on.
    """
    with serve(scene, origin_checked=False, clock=clock) as app:
        app.device.mode.value = "simulated"
        app.device._toggle_connect(None)
        assert app.device.robot.controller is not None
        assert app.device.start_live(owner) is None
        yield app
        if clock is not None:
            brake_live_on(clock, app)


def brake_live_on(clock: SteppedClock, app: App) -> None:
    """End ``app``'s Live loop, if any, braking to rest on ``clock``'s periods.

    On a stepped clock only advancing it lets the loop brake: closing the app
    without this would wait out the disconnect's join (5 s) for a loop that
    cannot move.
    """
    live = app.device.robot.live
    if live is None:
        return
    live.finish()
    assert run_until(clock, lambda: not live.running, limit=60.0), "Live braked to rest"


def websocket_handshake(port: int, origin: str) -> tuple[int, dict[str, str]]:
    """Status and headers of the websocket handshake a page from ``origin`` would send."""
    import http.client

    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    try:
        connection.request(
            "GET",
            "/",
            headers={
                "Upgrade": "websocket",
                "Connection": "Upgrade",
                "Origin": origin,
                "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ==",
                "Sec-WebSocket-Version": "13",
            },
        )
        response = connection.getresponse()
        return response.status, dict(response.getheaders())
    finally:
        connection.close()


# -- the browser ------------------------------------------------------------------------------


def require_browser() -> Any:
    """The Playwright sync API, or skip (fail under ``SCDM_REQUIRE_BROWSER=1``)."""
    required = os.environ.get("SCDM_REQUIRE_BROWSER") == "1"
    problem = None
    if not CHROMIUM.exists():
        problem = f"{CHROMIUM} is missing"
    try:
        from playwright import sync_api
    except ImportError:
        problem = problem or "playwright is not installed"
        sync_api = None
    if problem is not None:
        if required:
            pytest.fail(f"browser tests are required (SCDM_REQUIRE_BROWSER=1) but {problem}")
        pytest.skip(problem)
    return sync_api


@contextmanager
def launched_browser() -> Iterator[Any]:
    """Headless Chromium under Playwright, closed on exit (skips as :func:`require_browser`)."""
    sync_api = require_browser()
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
        try:
            yield browser
        finally:
            browser.close()


def open_page(
    browser: Any,
    app: App,
    *,
    nodes: Sequence[str] = ("/snake/joints",),
    refs: Sequence[str] = (),
    viewport: dict[str, int] | None = None,
    dpr: float | None = 0.5,
) -> Any:
    """A new page on ``app``, once the browser holds ``nodes`` and three.js objects ``refs``.

    Args:
        browser: A Playwright browser.
        app: The served app.
        nodes: Scene tree nodes that must have arrived.
        refs: Names whose three.js objects must exist (``nodeRefFromName``).
        viewport: The page's size in CSS pixels (default :data:`VIEWPORT`).
        dpr: Device pixels per CSS pixel (``?fixedDpr=``; 0.5 keeps software rendering
            fast); None: the browser's own.

    Returns:
        The page; the caller closes it.
    """
    page = browser.new_page(viewport=dict(viewport or VIEWPORT))
    page.set_default_timeout(TIMEOUT_MS)  # clicks and waits alike
    query = "" if dpr is None else f"?fixedDpr={dpr:g}"
    page.goto(f"http://127.0.0.1:{app.server.get_port()}/{query}")
    ready = ["window.__viserSceneTree"]
    ready += [f"window.__viserSceneTree.getState()['{node}']" for node in nodes]
    ready += [f"window.__viserMutable.nodeRefFromName['{ref}']" for ref in refs]
    page.wait_for_function(f"() => {' && '.join(ready)}", timeout=TIMEOUT_MS)
    return page


def client_array(page: Any, node: str, prop: str) -> np.ndarray:
    """A batched float prop of a scene node as the browser holds it, (n, 3)."""
    values = page.evaluate(
        "([node, prop]) => Array.from(window.__viserSceneTree.getState()[node]"
        ".message.props[prop])",
        [node, prop],
    )
    return np.asarray(values, dtype=float).reshape(-1, 3)


def wait_client_joints(page: Any, expected_mm: np.ndarray, timeout: float = 15.0) -> np.ndarray:
    """Wait until the browser's joint spheres sit at ``expected_mm``; returns what it shows."""
    deadline = time.monotonic() + timeout
    while True:
        shown = client_array(page, "/snake/joints", "batched_positions") / MM
        if np.allclose(shown, expected_mm, atol=0.05) or time.monotonic() > deadline:
            return shown
        time.sleep(0.1)


def wait_framed(page: Any, app: App, timeout: float = 60.0) -> None:
    """Wait until every browser is framed from its own report and ``page``'s camera is still.

    A browser reports its canvas and panel a moment after it loads, and the
    app then reframes it; a click aimed before that lands where the point was.
    """
    deadline = time.monotonic() + timeout
    last, still = None, 0
    while time.monotonic() < deadline:
        clients = app.server.get_clients()
        reported = all(app.tools.cameras.geometry(int(c)) is not None for c in clients)
        pose = page.evaluate(
            "() => { const c = window.__viserMutable.camera;"
            " return [...c.position.toArray(), ...c.quaternion.toArray(), c.fov, c.zoom]; }"
        )
        still = still + 1 if reported and pose == last else 0
        if still >= 3:  # unchanged over 0.6 s
            return
        last = pose
        time.sleep(0.2)
    raise AssertionError("the browser's camera never settled after framing")


POINT_SPOT = """(i) => {
  const m = window.__viserMutable;
  const props = window.__viserSceneTree.getState()['/path/points'].message.props;
  const p = props.batched_positions, s = props.batched_scales;
  const root = m.nodeRefFromName['/path/points'];
  const V = m.camera.position.constructor;
  const n = p.length / 3;
  const centres = [], radii = [];
  for (let k = 0; k < n; k++) {
    const r = s.length === n ? s[k] : s[3 * k];
    const c = root.localToWorld(new V(p[3 * k], p[3 * k + 1], p[3 * k + 2]));
    const e = root.localToWorld(new V(p[3 * k] + r, p[3 * k + 1], p[3 * k + 2]));
    centres.push(c); radii.push(e.distanceTo(c));
  }
  const rect = m.canvas.getBoundingClientRect();
  const screen = (v) => { const q = v.clone().project(m.camera);
    return [rect.left + (q.x + 1) / 2 * rect.width, rect.top + (1 - q.y) / 2 * rect.height]; };
  const first = (x, y) => {  // the sphere a ray through pixel (x, y) meets first
    const nx = (x - rect.left) / rect.width * 2 - 1, ny = 1 - (y - rect.top) / rect.height * 2;
    const o = new V(nx, ny, -1).unproject(m.camera);  // the near plane: any camera
    const d = new V(nx, ny, 0.5).unproject(m.camera).sub(o).normalize();
    let best = null, near = Infinity;
    for (let k = 0; k < n; k++) {
      const w = centres[k].clone().sub(o), along = w.dot(d);
      const miss = w.lengthSq() - along * along, r2 = radii[k] * radii[k];
      if (miss >= r2) continue;
      const t = along - Math.sqrt(r2 - miss);
      if (t > 0 && t < near) { near = t; best = k; }
    }
    return best;
  };
  const [cx, cy] = screen(centres[i]);
  const up = new V().setFromMatrixColumn(m.camera.matrixWorld, 1).multiplyScalar(radii[i]);
  const [ux, uy] = screen(centres[i].clone().add(up));
  const px = Math.hypot(ux - cx, uy - cy);
  // The rendered sphere is an icosphere a little inside the true one: stay within 0.7 r.
  for (const f of [0, 0.25, 0.45, 0.7]) {
    for (let a = 0; a < (f ? 16 : 1); a++) {
      const x = cx + f * px * Math.cos((a * Math.PI) / 8);
      const y = cy + f * px * Math.sin((a * Math.PI) / 8);
      if (first(x, y) === i) return [x, y];
    }
  }
  return null;
}"""


def point_on_screen(page: Any, index: int) -> tuple[float, float]:
    """A screen point (px) where a click meets control point ``index``'s sphere first.

    Its centre when nothing is in front of it, else a spot on its visible rim
    (from one side a nearer point can cover the centre of another).

    Raises:
        AssertionError: when every spot on its sphere is covered by nearer points.
    """
    spot = page.evaluate(POINT_SPOT, index)
    assert spot is not None, f"control point {index} is hidden behind nearer points"
    return tuple(spot)  # type: ignore[return-value]


GIZMO_ARROW = """([name, axis]) => {
  const m = window.__viserMutable;
  const root = m.nodeRefFromName[name];
  if (!root) return null;
  const rect = m.canvas.getBoundingClientRect();
  const V = root.position.constructor;
  const screen = (v) => { const p = v.clone().project(m.camera);
    return [rect.left + (p.x + 1) / 2 * rect.width, rect.top + (1 - p.y) / 2 * rect.height]; };
  const hits = [];
  root.traverse((o) => { if (o.isMesh && !o.visible) hits.push(o); });
  const o = hits[axis];
  o.geometry.computeBoundingBox();
  const c = new V(); o.geometry.boundingBox.getCenter(c); o.localToWorld(c);
  const origin = new V(); root.getWorldPosition(origin);
  return [screen(origin), screen(c)];
}"""


def gizmo_arrow(
    page: Any, axis: int, node: str = "/path/handle"
) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """Screen points (px) of a gizmo's centre and of the middle of one axis arrow.

    Each arrow of drei's PivotControls has an invisible picking cylinder;
    they come in x, y, z order.

    Args:
        page: The browser page.
        axis: 0, 1 or 2 for the x, y or z arrow.
        node: The gizmo's scene node.

    Returns:
        ``(centre, arrow)``, or None while the browser has not drawn the gizmo.
    """
    found = page.evaluate(GIZMO_ARROW, [node, axis])
    if found is None:
        return None
    origin, arrow = found
    return (float(origin[0]), float(origin[1])), (float(arrow[0]), float(arrow[1]))


def drag_mouse(
    page: Any, start: tuple[float, float], step: tuple[float, float], steps: int
) -> None:
    """Press the mouse at ``start``, move it ``steps`` times by ``step`` (px), release it."""
    page.mouse.move(*start)
    page.mouse.down()
    for k in range(1, steps + 1):
        page.mouse.move(start[0] + step[0] * k, start[1] + step[1] * k)
        time.sleep(0.03)
    page.mouse.up()


def sent_pose(handle: Any, point_mm: Any) -> Pose:
    """The pose a browser's update message carries, put on ``handle`` as viser puts it.

    Give the handlers this copy, not the shared handle: the app's worker may move
    the handle between a test's write and a handler's read, as it cannot move a
    message that has arrived.

    Args:
        handle: the transform control the browser drags.
        point_mm: where the browser put it (mm; may be hostile: NaN, huge).
    """
    position = tuple(float(v) * MM for v in np.asarray(point_mm, dtype=float))
    handle.position = position
    return Pose(str(handle.name), position, tuple(float(v) for v in handle.wxyz))  # type: ignore[arg-type]


def call_back(callback: Callable[[Any], Any], event: Any, timeout: float = 30.0) -> None:
    """Run a viser callback as viser does, and wait for what it queued to be handled.

    An async callback (the gizmos' :class:`~scdm_app.server.ordered.InOrder`) runs to
    its end; what it queued is then handled on its own thread before this returns.
    """
    owner = getattr(callback, "__self__", None)
    if isinstance(owner, InOrder):
        # Queued at once, as viser's loop does: starting an event loop here took long
        # enough for the app's worker to move the handle before its pose was copied.
        owner.put(event)
        assert owner.wait(timeout), "the gizmo's events were not handled in time"
        return
    result = callback(event)
    if inspect.isawaitable(result):
        asyncio.run(result)  # type: ignore[arg-type]
