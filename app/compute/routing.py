"""Routes and repairs for the editor, computed on a thread of their own.

A request (route to the goal, or repair the path) never runs on a GUI
callback: :meth:`RouteComputer.request` records it and returns. The thread
computes the newest request; one made while another computes replaces any
still waiting, and the answer of a request that a newer one replaced is
dropped, so pressing a button twice never queues work. The answer is a
:class:`Candidate`: a path shown beside the current one, with its region,
until the user accepts or discards it.
"""

from __future__ import annotations

import dataclasses
import threading
import time
import traceback
from collections.abc import Callable
from typing import Literal

import numpy as np

from scdm import ScdmError, Scene
from scdm.route import repair, route

from .planner import chunk_mesh

RouteKind = Literal["route", "repair"]


@dataclasses.dataclass(frozen=True)
class RouteRequest:
    """What to compute, for which scene and path.

    Attributes:
        kind: ``route`` (from path[0] to ``goal``) or ``repair`` (the edited path).
        scene: the scene with the edited path.
        goal: the goal (mm) of a route.
        generation: the scene's generation (another scene opened drops the answer).
        version: the path version the request was made on.
    """

    kind: RouteKind
    scene: Scene
    goal: np.ndarray | None
    generation: int
    version: int


@dataclasses.dataclass(frozen=True)
class Candidate:
    """A computed path to preview, or why there is none.

    Attributes:
        request: what was asked.
        ticket: the request's number (newer requests have larger ones).
        path: the candidate path (mm), or None when refused.
        text: one line for the panel: the result in figures, or the reason.
        region: the candidate's region as one mesh (vertices in mm, faces), or None.
        seconds: how long it took.
    """

    request: RouteRequest
    ticket: int
    path: np.ndarray | None
    text: str
    region: tuple[np.ndarray, np.ndarray] | None
    seconds: float


RouteDone = Callable[[Candidate], None]


class RouteComputer:
    """A thread computing the newest route or repair request.

    Args:
        on_done: called with each answer that no newer request replaced (from the thread).
    """

    def __init__(self, on_done: RouteDone) -> None:
        self._on_done = on_done
        self._cond = threading.Condition()
        self._waiting: tuple[int, RouteRequest] | None = None
        self._running: int | None = None
        self._running_kind: RouteKind = "route"
        self._tickets = 0
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name="scdm-app-route", daemon=True)
        self._thread.start()

    def request(self, request: RouteRequest) -> int:
        """Compute ``request`` next (it replaces one still waiting); returns its ticket."""
        with self._cond:
            self._tickets += 1
            self._waiting = (self._tickets, request)
            self._cond.notify_all()
            return self._tickets

    def cancel(self) -> None:
        """Drop the waiting request and the answer of the running one."""
        with self._cond:
            self._tickets += 1
            self._waiting = None

    def busy(self) -> RouteKind | None:
        """The kind of request running or waiting, or None."""
        with self._cond:
            if self._waiting is not None:
                return self._waiting[1].kind
            return self._running_kind if self._running is not None else None

    def close(self) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify_all()
        self._thread.join(2.0)

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._waiting is None and not self._stopped:
                    self._cond.wait()
                if self._stopped:
                    return
                ticket, request = self._waiting  # type: ignore[misc]
                self._waiting = None
                self._running, self._running_kind = ticket, request.kind
            answer = compute(request, ticket)
            with self._cond:
                self._running = None
                current = ticket == self._tickets
                self._cond.notify_all()
            if current:
                try:
                    self._on_done(answer)
                except Exception:  # the app reports its own errors; the thread lives on
                    traceback.print_exc()


def compute(request: RouteRequest, ticket: int) -> Candidate:
    """The answer to one request (never raises: a refusal or an error is its text)."""
    t0 = time.perf_counter()
    try:
        if request.kind == "route":
            found = route(request.scene, request.goal)
            path, assessment = found.path, found.assessment
            clear = (
                f"region {assessment.min_clearance:.1f} mm from the nearest obstacle"
                if np.isfinite(assessment.min_clearance)
                else "no obstacles"
            )
            text = (
                f"Route: {len(path)} points, {found.length:.0f} mm "
                f"({found.ratio:.2f} x the shortest free path), {clear}"
            )
        else:
            fixed = repair(request.scene)
            path, assessment = fixed.scene.path, fixed.assessment
            if not fixed.moved:
                text = "Repair: nothing to repair, the path passes every check"
            else:
                moved = ", ".join(f"path[{i}] {d:.1f} mm" for i, d in fixed.moved[:6])
                more = f" and {len(fixed.moved) - 6} more" if len(fixed.moved) > 6 else ""
                text = f"Repair: moved {moved}{more}"
    except ScdmError as exc:
        text = "; ".join(str(p) for p in exc.problems[:2]) or "no answer"
        return Candidate(request, ticket, None, text, None, time.perf_counter() - t0)
    except Exception as exc:
        traceback.print_exc()
        text = f"internal error: {type(exc).__name__}: {exc}"
        return Candidate(request, ticket, None, text, None, time.perf_counter() - t0)
    region = None
    if assessment.region is not None:
        # The preview's shells are coarse (subdivisions=0), like the app's pieces.
        mesh = chunk_mesh(assessment.region, 0, len(assessment.region.cores), b"", subdivisions=0)
        region = (mesh.vertices, mesh.faces)
    return Candidate(request, ticket, np.asarray(path), text, region, time.perf_counter() - t0)


__all__ = ["Candidate", "RouteComputer", "RouteKind", "RouteRequest", "compute"]
