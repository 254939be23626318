"""Sliding control points (SCP), Algorithm 2, computed exactly and vectorised.

Algorithm 2 slides a window of N + 2 control points along the path. Each
window ends with its head joint on the next path control point; the joint
points at that moment become the next window's control points (line 16).
Everything about a window (its control points, control angles and the span
of head sliding lengths it answers) depends only on the control points, so
the windows are computed once per control-point set (:class:`Windows`) and
any number of head sliding lengths are then answered against them with one
vectorised recursion over the links.

Computing the windows is itself a recursion in two directions: joint j of
window w depends on joints j, j + 1, j + 2 of window w - 1 and on joint
j + 1 of window w. All cells with the same ``s = w - j`` are therefore
independent, and the windows are filled one anti-diagonal at a time (a
wavefront), each a single numpy step over up to N cells, stored skewed so
that every step reads and writes contiguous slices.

With a drum base the physical robot keeps its wound joints on the drum
circle, one chord L apart. In window w the first ``max(0, N - w)`` joints
are wound; they are placed on the circle behind the first unwound joint
(the anchor), and those physical positions are what the next window starts
from, so the configuration is continuous in L_H and every link stays L
long. ``raw=True`` gives Algorithm 2 as printed instead, where wound joints
cut across the drum's chords (the reference solver's ``scp`` output).
"""

from __future__ import annotations

import bisect
import dataclasses
import math

import numpy as np
from scipy.optimize import brentq

from scdm._control_points import control_angles, cos_control_angles, split_path, tau_prev
from scdm._robot import DrumBase, DrumCircle

_TAU_TOL = 1e-9


@dataclasses.dataclass(frozen=True)
class Windows:
    """The sliding windows of one control-point set (Algorithm 2, lines 1-5 and 16).

    Attributes:
        control: (M, N + 2, 3) control points C_S of each window; unit j runs
            from point j to point j + 1, and every unit is exactly L long.
        cos_theta: (M, N) cos of the control angle at window point j + 1.
        x_start: (M,) head sliding length where each window begins.
        x_end: (M,) head sliding length where it ends (x_H of line 3).
        final: (N + 1, 3) joint points at the end of the last window.
        wound: (M,) number of joints held on the drum in each window.
        source: (M,) index of the scene's control line each window's head
            unit lies on.
    """

    control: np.ndarray
    cos_theta: np.ndarray
    x_start: np.ndarray
    x_end: np.ndarray
    final: np.ndarray
    wound: np.ndarray
    source: np.ndarray

    @property
    def start_joints(self) -> np.ndarray:
        """(M + 1, N + 1, 3) joint points at the start of each window, then the final ones."""
        return np.concatenate([self.control[:, :-1], self.final[None]], axis=0)

    @property
    def theta(self) -> np.ndarray:
        """(M, N) control angles with the case split of Eq. (5)."""
        return control_angles(self.control)


def compute_windows(
    start: np.ndarray,
    path: np.ndarray,
    link_length: float,
    *,
    drum: DrumBase | None = None,
    first_wound: int | None = None,
    x0: float = 0.0,
    first_segment: int = 0,
    exit_point: np.ndarray | None = None,
) -> Windows:
    """All windows for the path ``path`` (original control points), starting from joints ``start``.

    Args:
        start: (N + 1, 3) joint points when the first window begins;
            ``start[-1]`` is ``path[0]``.
        path: (K, 3) path control points, before clipping.
        link_length: L.
        drum: with a drum base, hold the wound joints on the drum circle.
        first_wound: with a drum, joints wound in the first window (default
            all N, as at the path's start).
        x0: head sliding length at which the first window begins.
        first_segment: index in the scene's path of the control line
            ``path[0] -> path[1]`` (for :attr:`Windows.source`).
        exit_point: where the body leaves the drum (the scene's path[0];
            default ``path[0]``).
    """
    n = start.shape[0] - 1
    split, source = split_path(path, link_length)
    source = source + first_segment
    parts: list[Windows] = []
    joints = start
    if drum is not None:
        wound = n if first_wound is None else first_wound
        exit_at = path[0] if exit_point is None else exit_point
        part, joints, split, source, x0 = _wound_phase(
            joints, split, source, link_length, drum, wound, x0, exit_at
        )
        parts.append(part)
    if split.shape[0] > 1:
        parts.append(_wavefront(joints, split, source, link_length, x0))
    return _concat_windows(parts, joints)


def _concat_windows(parts: list[Windows], final: np.ndarray) -> Windows:
    parts = [p for p in parts if p.x_end.size]
    if not parts:
        raise ValueError("no windows")
    if len(parts) == 1:
        return parts[0]
    return Windows(
        control=np.concatenate([p.control for p in parts]),
        cos_theta=np.concatenate([p.cos_theta for p in parts]),
        x_start=np.concatenate([p.x_start for p in parts]),
        x_end=np.concatenate([p.x_end for p in parts]),
        final=parts[-1].final,
        wound=np.concatenate([p.wound for p in parts]),
        source=np.concatenate([p.source for p in parts]),
    )


def _wavefront(
    start: np.ndarray, split: np.ndarray, source: np.ndarray, link_length: float, x0: float
) -> Windows:
    """Windows with nothing on a drum, filled one anti-diagonal ``s = w - j`` at a time."""
    n = start.shape[0] - 1
    m = split.shape[0] - 1
    big_l = float(link_length)
    seg = split[1:] - split[:-1]
    d_head = np.linalg.norm(seg, axis=1)
    e_head = split[:-1] + seg * (big_l / d_head)[:, None]  # Algorithm 2, line 4

    # Skewed storage: row s + off of y holds X[s + j, j] where X[w] are the
    # window-w control points; step s then reads rows s, s-1, s-2 and writes s+1.
    off = n + 1
    rows = m + n + 3
    y = np.full((rows, n + 2, 3), np.nan)
    ty = np.full((rows, n + 1), np.nan)
    cols = np.arange(n + 1)
    y[off - cols, cols] = start
    w_all = np.arange(m + 1)
    y[w_all - n + off, n] = split
    y[w_all[:-1] - n - 1 + off, n + 1] = e_head
    ty[w_all[:-1] - n + off, n] = d_head / big_l  # line 3
    for s in range(1 - n, m):
        j_lo, j_hi = max(0, -s), min(n - 1, m - 1 - s)
        if j_lo > j_hi:
            continue
        r = s + off
        a = y[r, j_lo : j_hi + 1]
        b = y[r - 1, j_lo + 1 : j_hi + 2]
        c = y[r - 2, j_lo + 2 : j_hi + 3]
        u, v = a - b, c - b
        cos = np.einsum("ij,ij->i", u, v) / np.sqrt(
            np.einsum("ij,ij->i", u, u) * np.einsum("ij,ij->i", v, v)
        )
        tau = tau_prev(ty[r - 1, j_lo + 1 : j_hi + 2], cos)  # line 11
        ty[r, j_lo : j_hi + 1] = tau
        y[r + 1, j_lo : j_hi + 1] = a + tau[:, None] * (b - a)  # line 10, Eq. (4)

    x = y[np.arange(m + 1)[:, None] - np.arange(n + 2)[None, :] + off, np.arange(n + 2)[None, :]]
    x_end = x0 + np.cumsum(d_head)
    return Windows(
        control=x[:m],
        cos_theta=cos_control_angles(x[:m]),
        x_start=np.concatenate([[x0], x_end[:-1]]),
        x_end=x_end,
        final=x[m, : n + 1],
        wound=np.zeros(m, int),
        source=source[1:],
    )


def _wound_phase(
    joints: np.ndarray,
    split: np.ndarray,
    source: np.ndarray,
    link_length: float,
    drum: DrumBase,
    wound: int,
    x0: float,
    exit_point: np.ndarray,
) -> tuple[Windows, np.ndarray, np.ndarray, np.ndarray, float]:
    """The windows while the drum still holds joints, one at a time.

    A window ends where Algorithm 2 ends it (the head at the next control
    point) or earlier, at the moment the tail-most free joint's neighbour
    reaches the drum's exit: there the path line is split (the head point is
    on it, so the path does not change) and the next window lets that joint
    go. So every joint leaves the drum exactly at the exit, and every window
    starts from the physical joints of the one before.

    Returns the windows, the joints after them, the rest of the split path
    (starting at the head) with its sources, and the sliding length reached.
    """
    n = joints.shape[0] - 1
    circle = drum.circle(exit_point, link_length)
    rec: dict[str, list] = {k: [] for k in ("control", "x_start", "x_end", "wound", "source")}
    i = 0
    head = split[0]
    while wound > 0 and i < split.shape[0] - 1:
        target = split[i + 1]
        window = _WoundWindow(joints, head, target, wound, circle)
        reach, release = window.end()
        end_head = target if reach >= window.full else head + window.u * (reach * link_length)
        rec["control"].append(window.control)
        rec["x_start"].append(x0)
        x0 = x0 + reach * link_length
        rec["x_end"].append(x0)
        rec["wound"].append(wound)
        rec["source"].append(source[i + 1])
        joints = window.joints_at(reach)
        joints[n] = end_head
        if reach >= window.full:
            i += 1
            head = target
        else:
            head = end_head
        wound -= int(release)
    rest = np.vstack([head[None], split[i + 1 :]])
    rest_source = np.concatenate([[source[i]], source[i + 1 :]])
    control = np.array(rec["control"]).reshape(-1, n + 2, 3)
    part = Windows(
        control=control,
        cos_theta=cos_control_angles(control) if control.size else np.zeros((0, n)),
        x_start=np.array(rec["x_start"], float),
        x_end=np.array(rec["x_end"], float),
        final=joints,
        wound=np.array(rec["wound"], int),
        source=np.array(rec["source"], int),
    )
    return part, joints, rest, rest_source, x0


class _WoundWindow:
    """One window while joints 0..wound-1 are on the drum (used by :func:`_wound_phase`)."""

    def __init__(
        self,
        joints: np.ndarray,
        head: np.ndarray,
        target: np.ndarray,
        wound: int,
        circle: DrumCircle,
    ) -> None:
        self.n = joints.shape[0] - 1
        self.wound, self.circle = wound, circle
        link_length = circle.link_length
        length = float(np.linalg.norm(target - head))
        self.u = (target - head) / length
        self.full = length / link_length  # tau of the head when it reaches the target
        self.control = np.vstack([joints, head + self.u * link_length])  # line 4
        self.cos = cos_control_angles(self.control).tolist()
        j = wound
        self.a, self.d = self.control[j].tolist(), (self.control[j + 1] - self.control[j]).tolist()

    def taus(self, tau_head: float) -> list[float]:
        """Coefficients from the head down to the first free joint (line 11), as floats."""
        out = [tau_head]
        for j in range(self.n - 1, self.wound - 1, -1):
            t, c = out[-1], self.cos[j]
            out.append(1.0 - t * c - math.sqrt(max(0.0, 1.0 - t * t * (1.0 - c * c))))
        return out[::-1]  # out[0] is joint `wound`

    def slot(self, tau_head: float) -> float:
        """Angle of the last wound joint's slot from the exit (> 0 while behind it)."""
        t = self.taus(tau_head)[0]
        a, d = self.a, self.d
        return self.circle.behind_scalar(a[0] + t * d[0], a[1] + t * d[1], a[2] + t * d[2])

    def end(self) -> tuple[float, bool]:
        """Head factor where this window ends, and whether a joint leaves the drum there."""
        at_end = self.slot(self.full)
        if at_end > 1e-12:
            return self.full, False
        if at_end >= -1e-12:
            return self.full, True
        if self.slot(0.0) <= 1e-12:
            return 0.0, True
        reach = brentq(self.slot, 0.0, self.full, xtol=1e-13, rtol=1e-14)
        return (self.full, True) if self.full - reach < 1e-12 else (reach, True)

    def joints_at(self, tau_head: float) -> np.ndarray:
        j0 = self.wound
        taus = np.array(self.taus(tau_head))
        ctrl = self.control
        joints = np.empty((self.n + 1, 3))
        joints[j0:] = ctrl[j0 : self.n + 1] + taus[:, None] * (
            ctrl[j0 + 1 :] - ctrl[j0 : self.n + 1]
        )
        phi, _ = self.circle.behind(joints[j0])
        joints[:j0] = self.circle.points(phi + (j0 - 1 - np.arange(j0)) * self.circle.step)
        return joints


@dataclasses.dataclass(frozen=True)
class Answer:
    """Joint points for a batch of head sliding lengths, with the recursion's state.

    Attributes:
        joints: (T, N + 1, 3) joint points, tail first.
        window: (T,) window index answering each length.
        taus: (T, N + 1) interpolation coefficients on each window unit.
        wound: (T,) joints held on the drum (0 without a drum or in raw mode).
        drum_rotation: (T,) drum rotation (rad) since L_H = 0, positive about
            the drum axis; NaN without a drum or in raw mode.
        valid: (T,) the recursion stayed on its control lines (tau in [0, 1]).
        bad_joint: (T,) first joint (tail-most) whose tau left [0, 1], or -1.
        drum_feasible: (T,) the wound part could be closed on the circle.
    """

    joints: np.ndarray
    window: np.ndarray
    taus: np.ndarray
    wound: np.ndarray
    drum_rotation: np.ndarray
    valid: np.ndarray
    bad_joint: np.ndarray
    drum_feasible: np.ndarray


class Query:
    """Answers head sliding lengths against one set of windows (Algorithm 2, lines 6-14).

    Everything that depends only on the windows (unit directions, cosines,
    the drum circle) is prepared once here, so that a batch costs one
    vectorised recursion over the links and a single length a few
    microseconds of plain float arithmetic.
    """

    def __init__(
        self,
        windows: Windows,
        link_length: float,
        *,
        drum: DrumBase | None,
        exit_point: np.ndarray,
    ) -> None:
        self.windows = windows
        self.link_length = float(link_length)
        self.n = windows.cos_theta.shape[1]
        self.x_start, self.x_end = windows.x_start, windows.x_end
        self.start = np.ascontiguousarray(windows.control[:, :-1])
        self.diff = np.ascontiguousarray(windows.control[:, 1:] - windows.control[:, :-1])
        self.cos_t = np.ascontiguousarray(windows.cos_theta.T)  # (N, M): one row per joint
        self.sin2_t = 1.0 - self.cos_t * self.cos_t
        self.circle = drum.circle(exit_point, link_length) if drum is not None else None
        self.released = release_rotation(windows, drum, exit_point) if drum else math.nan
        self._lists: tuple[list, list, list] | None = None

    def batch(self, head_lengths: np.ndarray) -> Answer:
        """Answer (T,) lengths inside the windows' span in one vectorised pass."""
        h = np.asarray(head_lengths, dtype=float)
        n, big_l = self.n, self.link_length
        w = np.minimum(np.searchsorted(self.x_end, h, side="left"), len(self.x_end) - 1)
        taus = np.empty((n + 1,) + h.shape)
        taus[n] = (h - self.x_start[w]) / big_l  # line 7
        cos, sin2 = self.cos_t[:, w], self.sin2_t[:, w]
        with np.errstate(invalid="ignore"):
            for j in range(n - 1, -1, -1):  # lines 9-12, vectorised over the lengths
                t = taus[j + 1]
                taus[j] = 1.0 - t * cos[j] - np.sqrt(1.0 - t * t * sin2[j])
        taus = taus.T
        joints = self.start[w] + taus[..., None] * self.diff[w]  # line 10, Eq. (4)

        wound = self.windows.wound[w]
        unwound = np.arange(n + 1)[None, :] >= wound[:, None]
        off_line = ~((taus >= -_TAU_TOL) & (taus <= 1.0 + _TAU_TOL)) & unwound
        valid = ~off_line.any(axis=1)
        bad = np.where(valid, -1, n - np.argmax(off_line[:, ::-1], axis=1))
        rotation = np.full(h.shape, np.nan)
        feasible = np.ones(h.shape, bool)
        if self.circle is not None:
            rotation, feasible = _close_on_drum(joints, wound, self.circle, self.released)
        return Answer(joints, w, taus, wound, rotation, valid, bad, feasible)

    def single(self, head_length: float) -> np.ndarray | None:
        """Joint points (N + 1, 3) for one length in plain floats; None if not exact."""
        if self._lists is None:
            self._lists = (
                self.x_end.tolist(),
                self.x_start.tolist(),
                self.windows.cos_theta.tolist(),
            )
        x_end, x_start, cos_rows = self._lists
        w = min(bisect.bisect_left(x_end, head_length), len(x_end) - 1)
        n = self.n
        m = int(self.windows.wound[w])
        t = (head_length - x_start[w]) / self.link_length
        taus = [0.0] * (n + 1)
        taus[n] = t
        cos = cos_rows[w]
        for j in range(n - 1, m - 1, -1):
            c = cos[j]
            root = 1.0 - t * t * (1.0 - c * c)
            t = 1.0 - t * c - math.sqrt(root if root > 0.0 else 0.0)
            if not -_TAU_TOL <= t <= 1.0 + _TAU_TOL:
                return None
            taus[j] = t
        joints = self.start[w] + np.array(taus)[:, None] * self.diff[w]
        if m:
            a = joints[m]
            phi = self.circle.behind_scalar(a[0], a[1], a[2])
            joints[:m] = self.circle.points(phi + (m - 1 - np.arange(m)) * self.circle.step)
        return joints


def answer(
    windows: Windows,
    head_lengths: np.ndarray,
    link_length: float,
    *,
    drum: DrumBase | None,
    exit_point: np.ndarray,
) -> Answer:
    """Answer head sliding lengths (T,) against windows (see :class:`Query`)."""
    return Query(windows, link_length, drum=drum, exit_point=exit_point).batch(head_lengths)


def _close_on_drum(
    joints: np.ndarray,
    wound: np.ndarray,
    circle: DrumCircle,
    release_rotation: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Move wound joints onto the drum circle in place; return drum rotation and feasibility."""
    n = joints.shape[1] - 1
    rotation = np.full(joints.shape[0], release_rotation)
    feasible = np.ones(joints.shape[0], bool)
    on = np.flatnonzero(wound > 0)
    if on.size:
        m = wound[on]
        phi, feasible[on] = circle.behind(joints[on, m])
        rows, cols = np.nonzero(np.arange(n + 1)[None, :] < m[:, None])
        # Slot k behind the anchor's neighbour is at phi + k step: rotate (cos phi, sin phi)
        # by precomputed (cos k step, sin k step) instead of evaluating a cosine per joint.
        k = m[rows] - 1 - cols
        ck, sk = np.cos(np.arange(n + 1) * circle.step), np.sin(np.arange(n + 1) * circle.step)
        cp, sp = np.cos(phi)[rows], np.sin(phi)[rows]
        ca, sa = cp * ck[k] - sp * sk[k], sp * ck[k] + cp * sk[k]
        r = circle.radius
        joints[on[rows], cols] = (
            circle.center + (r * ca)[:, None] * circle.e1 + (r * sa)[:, None] * circle.e2
        )
        # The tail's slot started N steps from the exit; the rotation is how far it moved.
        rotation[on] = n * circle.step - (phi + (m - 1) * circle.step)
    return rotation, feasible


def release_rotation(windows: Windows, drum: DrumBase, exit_point: np.ndarray) -> float:
    """Drum rotation once the tail has left the drum: the value it had when it let go.

    NaN when the tail is still wound at the path's end.
    """
    released = np.flatnonzero(windows.wound == 0)
    if released.size == 0:
        return math.nan
    n = windows.control.shape[1] - 2
    link_length = float(np.linalg.norm(windows.control[0, 1] - windows.control[0, 0]))
    tail = windows.control[released[0], 0]
    e1, e2 = drum.plane_axes(exit_point)
    rel = tail - drum.center
    return float(n * drum.angle_step(link_length) - math.atan2(rel @ e2, rel @ e1))


def validate_lengths(head_lengths: np.ndarray, path_length: float) -> np.ndarray:
    """Which head lengths are finite and inside [0, path_length] (to 1e-9 relative)."""
    tol = 1e-9 * max(path_length, 1.0)
    h = np.asarray(head_lengths, dtype=float)
    return np.isfinite(h) & (h >= -tol) & (h <= path_length + tol)
