"""Whether a motion drives the body into an obstacle, before anything moves.

Questions a controller front end must answer before it sends:

- :func:`first_contact`: the first configuration of a planned motion (its
  samples, in time order) in which a link meets an obstacle. ``scdm send``
  and the app's Send verdict refuse a plan that has one.
- :func:`obstacle_free_span`: the head lengths around where the robot is
  that it may reach without the body meeting an obstacle. Teleoperation
  keeps the online follower inside it, so the head brakes before a contact
  instead of stopping after one.
- :func:`contact_check`: the check a controller runs on its approach move
  (from the measured pose to a plan's first sample) before anything moves.

The body is the capsule of radius ``link_diameter / 2`` around each link, as
in :func:`scdm.safety.check_body`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from scdm.errors import InputError, Problem
from scdm.safety.kernels import segment_clearances
from scdm.scene.obstacles import Obstacle
from scdm.scp.solver import SlidingControlPoints

CONTACT_CHUNK = 256
"""Configurations checked at once: bounds the distance table's memory on long plans."""

ARC_PER_CHORD = 2.0
"""Bound on a joint's way between two span samples over its chord.

Samples are L / 64 of head travel apart; over that a joint's path turns by
far less than the ~3.8 rad an arc needs to be twice its chord."""

SPAN_STEP_SHARE = 1.0 / 64.0
"""Head-length step of :func:`obstacle_free_span`'s samples, as a share of the link length."""


@dataclasses.dataclass(frozen=True)
class MotionContact:
    """The first configuration of a motion in which the body meets an obstacle.

    Attributes:
        row: the configuration (sample) index.
        link: the deepest link there, j between joints j and j + 1 (tail first).
        obstacle_index: the obstacle it meets, as indexed in the scene.
        obstacle: its name.
        depth: how far the link's surface enters it there (mm; exact for
            primitives, a lower bound for meshes).
        rows: how many configurations of the motion are in contact in all.
        deepest: the largest depth over all of them (mm; any obstacle).
    """

    row: int
    link: int
    obstacle_index: int
    obstacle: str
    depth: float
    rows: int
    deepest: float

    def describe(self, where: str = "") -> str:
        """One line: which link meets which obstacle first, ``where``, and how deep it gets.

        Args:
            where: where the first contact is, e.g. ``"at head 240.0 mm"``.
        """
        at = f" {where}" if where else ""
        return (
            f"link {self.link} meets obstacle {self.obstacle_index} ({self.obstacle}){at}, "
            f"{self.depth:.2f} mm deep there; {self.deepest:.2f} mm at the deepest"
        )


def first_contact(
    joints: np.ndarray,
    obstacles: Sequence[Obstacle],
    *,
    diameter: float,
    chunk: int = CONTACT_CHUNK,
) -> MotionContact | None:
    """The first configuration (in row order) where a link meets an obstacle, or None.

    Args:
        joints: (T, N + 1, 3) joint points of the motion's samples (mm);
            rows with a NaN (no configuration) are skipped.
        obstacles: the scene's obstacles.
        diameter: the body's diameter (mm).
        chunk: configurations checked at once.
    """
    joints = np.asarray(joints, dtype=float)
    if joints.ndim != 3 or joints.shape[-1] != 3:
        raise InputError(Problem("joints", f"expected (T, N + 1, 3), got shape {joints.shape}"))
    if not obstacles:
        return None
    first: MotionContact | None = None
    rows, deepest = 0, 0.0
    for start in range(0, len(joints), max(int(chunk), 1)):
        block = joints[start : start + chunk]
        ok = np.isfinite(block).all(axis=(1, 2))
        if not ok.any():
            continue
        clearance, nearest = link_clearance(block[ok], obstacles, diameter=diameter, needed=0.0)
        hit = (clearance < 0.0).any(axis=1)
        rows += int(hit.sum())
        deepest = max(deepest, float(-clearance.min()))
        if first is None and hit.any():
            k = int(np.argmax(hit))
            link = int(np.argmin(clearance[k]))
            index = int(nearest[k, link])
            first = MotionContact(
                row=start + int(np.flatnonzero(ok)[k]),
                link=link,
                obstacle_index=index,
                obstacle=obstacles[index].name,
                depth=float(-clearance[k, link]),
                rows=0,
                deepest=0.0,
            )
    return None if first is None else dataclasses.replace(first, rows=rows, deepest=deepest)


def contact_check(
    obstacles: Sequence[Obstacle], *, diameter: float
) -> Callable[[np.ndarray], str | None]:
    """A check of a short motion's bodies against ``obstacles``, for a controller to run.

    A controller's approach move (:func:`scdm.hardware.approach.checked_approach`) is
    checked by whoever knows the scene, since the hardware stage never imports this
    one: this gives it the scene's obstacles and the body's diameter.

    Args:
        obstacles: the scene's obstacles.
        diameter: the body's diameter (mm).

    Returns:
        A callable taking joint points (K, N + 1, 3), in the order the body passes them,
        and returning None when every one is clear, else one line: "meets an obstacle:
        link j meets obstacle i (name) at step k of K - 1, ... mm deep there; ...".
    """
    kept = tuple(obstacles)

    def check(joints: np.ndarray) -> str | None:
        contact = first_contact(joints, kept, diameter=diameter)
        if contact is None:
            return None
        where = f"at step {contact.row} of {len(joints) - 1}"
        return f"meets an obstacle: {contact.describe(where)}"

    return check


def obstacle_free_span(
    solver: SlidingControlPoints,
    obstacles: Sequence[Obstacle],
    *,
    diameter: float,
    head_length: float,
    step: float | None = None,
) -> tuple[float, float]:
    """The head lengths around ``head_length`` the robot can reach with the body clear.

    The body is sampled every ``step`` of head length over the whole path.
    A sample counts as clear only when its clearance exceeds
    :data:`ARC_PER_CHORD` times the largest chord any joint moves to either
    neighbouring sample: a joint's way between two samples is no longer than
    that, so the body is then clear everywhere up to both neighbours. The
    span runs from the first clear sample after the last unclear one below
    ``head_length`` to the last clear sample before the first unclear one
    above it (the path's ends when there is none). Head lengths without a
    configuration count as unclear (the follower cannot go there either).

    Args:
        solver: the path's solver.
        obstacles: the scene's obstacles.
        diameter: the body's diameter (mm).
        head_length: where the head is (mm).
        step: sample spacing (mm); default L / 64.

    Returns:
        ``(low, high)`` head lengths (mm), ``low <= head_length <= high``.

    Raises:
        InputError: the body at ``head_length`` is not clear (it meets an
            obstacle or comes within the sampling margin of one), or the
            head length is off the path.
    """
    length = solver.path_length
    h0 = float(head_length)
    if not (math.isfinite(h0) and 0.0 <= h0 <= length):
        raise InputError(Problem("head_length", f"{h0!r} is outside the path [0, {length:.3f}]"))
    if not obstacles:
        return 0.0, length
    spacing = solver.link_length * SPAN_STEP_SHARE if step is None else float(step)
    heads = np.union1d(np.linspace(0.0, length, max(math.ceil(length / spacing), 1) + 1), [h0])
    sol = solver.solve(heads)
    joints = sol.joints
    ok: np.ndarray = np.asarray(np.isfinite(joints).all(axis=(1, 2)))
    margin = _sampling_margin(heads, joints, ok)
    clearance = np.full(len(heads), -math.inf)
    for start in range(0, len(heads), CONTACT_CHUNK):
        block = slice(start, start + CONTACT_CHUNK)
        good = np.flatnonzero(ok[block]) + start
        if len(good):
            links, _ = link_clearance(
                joints[good], obstacles, diameter=diameter, needed=margin[good]
            )
            clearance[good] = links.min(axis=1)
    clear = clearance > margin
    i0 = int(np.searchsorted(heads, h0))
    if not clear[i0]:
        raise InputError(
            Problem(
                "head_length",
                f"the body at {h0:.1f} mm is not clear of the obstacles "
                f"(clearance {clearance[i0]:.2f} mm, needs more than {margin[i0]:.2f} mm)",
            )
        )
    below = np.flatnonzero(~clear[:i0])
    above = np.flatnonzero(~clear[i0:])
    low = 0.0 if not len(below) else float(heads[below[-1] + 1])
    high = length if not len(above) else float(heads[i0 + above[0] - 1])
    return min(low, h0), max(high, h0)


def link_clearance(
    joints: np.ndarray,
    obstacles: Sequence[Obstacle],
    *,
    diameter: float,
    needed: float | np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Clearance of every link, exact wherever it may be ``needed`` or less.

    :func:`~scdm.safety.check_body`'s clearance computed only where it
    matters: a ball around each obstacle bounds its clearance from below
    (centre distance minus ball radius), and only the link-obstacle pairs
    whose bound is ``needed`` or less get the exact distance. A box or mesh
    far from the body then costs a point-segment distance; a sphere is its
    own ball, exact at once.

    Args:
        joints: (T, N + 1, 3) joint points, all finite.
        obstacles: the obstacles (at least one).
        diameter: the body's diameter (mm).
        needed: clearance (mm) up to which values are exact: a number, or
            one per configuration (T,).

    Returns:
        ``(clearance, nearest)``, both (T, N): each link's clearance to its
        nearest obstacle (exact where it is ``needed`` or less, else a lower
        bound above ``needed``) and that obstacle's index.
    """
    t, n = joints.shape[0], joints.shape[1] - 1
    a = joints[:, :-1].reshape(-1, 3)
    b = joints[:, 1:].reshape(-1, 3)
    limit = np.repeat(np.broadcast_to(np.asarray(needed, dtype=float), (t,)), n)
    best, nearest = segment_clearances(a, b, obstacles, radius=diameter / 2.0, needed=limit)
    return best.reshape(t, n), nearest.reshape(t, n)


def _sampling_margin(heads: np.ndarray, joints: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """(K,) how far the body can move between each sample and its neighbours (mm)."""
    moved = np.full(len(heads) - 1, math.inf)
    both = ok[:-1] & ok[1:]
    if both.any():
        moved[both] = np.linalg.norm(np.diff(joints, axis=0)[both], axis=-1).max(axis=1)
    gap = np.concatenate([[0.0], moved, [0.0]])
    return ARC_PER_CHORD * np.maximum(gap[:-1], gap[1:])


__all__ = [
    "ARC_PER_CHORD",
    "CONTACT_CHUNK",
    "MotionContact",
    "contact_check",
    "first_contact",
    "link_clearance",
    "obstacle_free_span",
]
