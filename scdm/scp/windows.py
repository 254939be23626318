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
circle, one chord L apart, where Algorithm 2 moves them along the drum's
chords. That is a step after Algorithm 2 (:func:`_close_on_drum`): joint j
is on the drum while L_H < (N - j) L, the body length between it and the
head, and the wound joints are placed on the circle behind the first free
joint, so every link stays L long and the free joints are exactly
Algorithm 2's. ``raw=True`` skips the step (the reference solver's ``scp``
output).
"""

from __future__ import annotations

import bisect
import dataclasses
import functools
import math

import numpy as np

from scdm.model.control_points import control_angles, split_path
from scdm.scene.robot import DrumBase, DrumCircle
from scdm.scp.handover import EXIT_BLEND, ExitSchedule, exit_schedule
from scdm.tolerances import LENGTH_RTOL, ROUNDING_RTOL, TAU_TOL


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
        source: (M,) index of the scene's control line each window's head
            unit lies on.
    """

    control: np.ndarray
    cos_theta: np.ndarray
    x_start: np.ndarray
    x_end: np.ndarray
    final: np.ndarray
    source: np.ndarray

    @functools.cached_property
    def theta(self) -> np.ndarray:
        """(M, N) control angles with the case split of Eq. (5) (computed once)."""
        return control_angles(self.control)

    def theta_at(self, window: np.ndarray) -> np.ndarray:
        """(T, N) control angles of the windows ``window`` (T,), equal to ``theta[window]``.

        Fewer lengths than windows (one length, as a drag frame or a control
        period asks) take only their own rows, not the whole (M, N) table
        that :attr:`theta` computes once for a batch.
        """
        if "theta" in self.__dict__ or len(window) >= len(self.x_end):
            return self.theta[window]
        return control_angles(self.control[window])


@dataclasses.dataclass(frozen=True)
class KnownTail:
    """Windows an earlier solve found for control lines an edit left as they were.

    Window w + 1 depends only on window w and the path's units (Algorithm 2,
    line 16), so once a recomputed window equals the earlier solve's window on
    the same unit bit for bit, every later one does too: an edit's ripple dies
    out (on a 100-link path some 180 windows after the moved point) and what
    follows is taken as it was, not recomputed.

    Attributes:
        line: index in the scene's path of the first control line the edit left
            as it was; every line after it is unchanged too.
        control: (R, N + 2, 3) the earlier windows whose head unit lies on those
            lines, in order (:attr:`Windows.control`).
        cos_theta: (R, N) their control angles' cosines.
        final: (N + 1, 3) joint points at the end of the last of them.
    """

    line: int
    control: np.ndarray
    cos_theta: np.ndarray
    final: np.ndarray


def compute_windows(
    start: np.ndarray,
    path: np.ndarray,
    link_length: float,
    *,
    x0: float = 0.0,
    first_segment: int = 0,
    known: KnownTail | None = None,
) -> Windows:
    """All windows for the path ``path`` (original control points), starting from joints ``start``.

    Args:
        start: (N + 1, 3) joint points when the first window begins;
            ``start[-1]`` is ``path[0]``.
        path: (K, 3) path control points, before clipping.
        link_length: L.
        x0: head sliding length at which the first window begins.
        first_segment: index in the scene's path of the control line
            ``path[0] -> path[1]`` (for :attr:`Windows.source`).
        known: windows an earlier solve found on the unchanged end of the path;
            the recursion stops where it meets them (the answer is the same).
    """
    split, source = split_path(path, link_length)
    return _wavefront(start, split, source + first_segment, link_length, x0, known=known)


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
        source=np.concatenate([p.source for p in parts]),
    )


KNOWN_CHECK_EVERY = 4
"""Wavefront steps between looks for the known tail (a look costs about two steps' work)."""


def _wavefront(
    start: np.ndarray,
    split: np.ndarray,
    source: np.ndarray,
    link_length: float,
    x0: float,
    *,
    known: KnownTail | None = None,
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
    cy = np.full((rows, max(n, 1)), np.nan)  # cos(theta) at X[s + j, j + 1], skewed as y
    cols = np.arange(n + 1)
    y[off - cols, cols] = start
    w_all = np.arange(m + 1)
    y[w_all - n + off, n] = split
    y[w_all[:-1] - n - 1 + off, n + 1] = e_head
    ty[w_all[:-1] - n + off, n] = d_head / big_l  # line 3
    look = _KnownLook(known, source[1:], n, off) if known is not None else None
    met = m  # the first window taken from ``known`` (m: none)
    look_at = max(look.first, 2 - n) if look is not None and look.usable else -n  # -n: never
    # nn[r, j]: |X[w, j] - X[w, j + 1]|^2 of cell (w, j) on diagonal r - off, so a unit's
    # length is computed once (it is v of cell (w, j - 1) on the next diagonal); j = n: the
    # head unit's.
    nn = np.full((rows, n + 1), np.nan)
    head_unit = e_head - split[:-1]
    nn[w_all[:-1] - n + off, n] = np.vecdot(head_unit, head_unit)
    # ac[r - 2, 0, j] is y[r, j] (a) and ac[r - 2, 1, j] is y[r - 2, j + 2] (c): one step
    # in memory apart, so u = a - b and v = c - b are one subtraction.
    item = y.itemsize
    ac = np.lib.stride_tricks.as_strided(
        y[2:],
        shape=(rows - 2, 2, n + 2, 3),
        strides=(y.strides[0], -2 * (n + 1) * 3 * item, y.strides[1], item),
        writeable=False,
    )
    uv_buf, dots = np.empty((2, n, 3)), np.empty((2, n))
    one = np.array(1.0)  # a 0-d array: a Python float operand costs numpy a conversion
    sqrt, vecdot, sub = np.sqrt, np.vecdot, np.subtract
    # This loop is a drag frame's cost and numpy's per-call overhead is all of it: the
    # arithmetic is written in as few calls as the recursion allows (the same operations,
    # so the same bits, as cos_control_angles and tau_prev).
    for s in range(1 - n, m):
        j_lo, j_hi = max(0, -s), min(n - 1, m - 1 - s)
        if j_lo > j_hi:
            continue
        r = s + off
        hi = j_hi + 1
        uv = sub(ac[r - 2, :, j_lo:hi], y[r - 1, j_lo + 1 : hi + 1], out=uv_buf[:, : hi - j_lo])
        u = uv[0]
        d = vecdot(u, uv, out=dots[:, : hi - j_lo])  # u.u and u.v
        nn[r, j_lo:hi] = d[0]
        cos = cy[r, j_lo:hi]
        np.divide(d[1], sqrt(d[0] * nn[r - 1, j_lo + 1 : hi + 1]), out=cos)
        t = ty[r - 1, j_lo + 1 : hi + 1]  # line 11: tau_prev of the head-side joint's tau
        root = t * t
        root *= sub(one, cos * cos)
        sub(one, root, out=root)
        tau = sub(one, t * cos, out=ty[r, j_lo:hi])
        tau -= sqrt(root, out=root)
        u *= tau[:, None]
        sub(ac[r - 2, 0, j_lo:hi], u, out=y[r + 1, j_lo:hi])  # line 10, Eq. (4): b - a is -u
        if s + 1 == look_at:  # look is set
            if look.met(y, look_at):  # type: ignore[union-attr]
                met = look_at
                break
            look_at += KNOWN_CHECK_EVERY

    x_end = x0 + np.cumsum(d_head)
    count = min(met, m) + 1  # windows computed here (the last one's start is the final joints)
    x = _unskewed(y, count, off)
    # The recursion's own cosines (every window's, each computed once on its diagonal):
    # recomputing them from the control points was half of a drag frame's solve.
    cos_theta = np.clip(_unskewed(cy, count - 1, off), -1.0, 1.0)
    if met < m:
        tail = met - look.first  # type: ignore[union-attr]
        x = np.concatenate([x[:met], known.control[tail:]])  # type: ignore[union-attr]
        cos_theta = np.concatenate([cos_theta, known.cos_theta[tail:]])  # type: ignore[union-attr]
        final = known.final  # type: ignore[union-attr]
    else:
        x = np.ascontiguousarray(x)
        final = x[m, : n + 1]
    return Windows(
        control=x[:m],
        cos_theta=cos_theta,
        x_start=np.concatenate([[x0], x_end[:-1]]),
        x_end=x_end,
        final=final,
        source=source[1:],
    )


def _unskewed(skewed: np.ndarray, count: int, off: int) -> np.ndarray:
    """Windows ``0..count - 1`` of the wavefront's skewed storage, as a view: X[w, j].

    Row s + off of the storage holds cell (s + j, j), so cell (w, j) is at row
    w - j + off: a constant step apart in memory along both w and j, which a
    strided view reads without the fancy index's gather (a tenth of a drag frame's
    windows on 100 links).
    """
    row, col = skewed.strides[:2]
    return np.lib.stride_tricks.as_strided(
        skewed[off:],
        shape=(count,) + skewed.shape[1:],
        strides=(row, col - row) + skewed.strides[2:],
        writeable=False,
    )


class _KnownLook:
    """Tells when the wavefront's newest complete window is the known tail's (see KnownTail)."""

    def __init__(self, known: KnownTail, window_source: np.ndarray, n: int, off: int) -> None:
        self.known = known
        # Local window ``first`` is the known tail's first: its head unit and all later
        # ones lie on the unchanged lines, so the counts must agree.
        self.first = int(np.searchsorted(window_source, known.line, side="left"))
        self.usable = len(known.control) == len(window_source) - self.first
        self.off = off
        self.rows = off - np.arange(n + 2)
        self.cols = np.arange(n + 2)
        # The known windows' tail joints as plain floats: a look compares three of them
        # in Python, a tenth of what np.array_equal costs (45 looks in a far drag frame).
        self.tails: list[list[float]] = known.control[:, 0].tolist() if self.usable else []

    def met(self, y: np.ndarray, w: int) -> bool:
        """Window ``w`` (complete once step w - 1 is done) equals the known one on its unit."""
        if not self.first <= w < self.first + len(self.known.control):
            return False
        # The tail joint first: a look at three numbers rules out most windows.
        if y[w + self.off, 0].tolist() != self.tails[w - self.first]:
            return False
        old = self.known.control[w - self.first]
        return bool(np.array_equal(y[w + self.rows, self.cols], old))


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
        bad_joint: (T,) the head-most joint whose tau left [0, 1], or -1.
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


BATCH_ELEMENTS = 2**17
"""Lengths times joints per part of a batch: (part, N + 1) float arrays of 1 MB. Whole
batches of 100,000 lengths spent a third of their time on fresh pages for their temporaries;
parts of a quarter of this size pay numpy's per-call overhead (benchmarks/bench_scp.py)."""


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
        # One (W, N + 1) table per coordinate: a batch builds its joints coordinate by
        # coordinate from gathers of these, with no (T, N + 1, 3) temporaries.
        self._start_xyz = [np.ascontiguousarray(self.start[..., c]) for c in range(3)]
        self._diff_xyz = [np.ascontiguousarray(self.diff[..., c]) for c in range(3)]
        self.cos_t = np.ascontiguousarray(windows.cos_theta.T)  # (N, M): one row per joint
        self.sin2_t = 1.0 - self.cos_t * self.cos_t
        self.circle = drum.circle(exit_point, link_length) if drum is not None else None
        self._lists: tuple[list, list, list] | None = None
        self._start_rows: list[list[list[float]]] = []
        self._diff_rows: list[list[list[float]]] = []
        self.schedule: ExitSchedule | None = None
        self.released = math.nan  # drum rotation once the tail has left the drum
        if self.circle is not None:
            self.schedule = exit_schedule(
                lambda h: self._raw(h)[2],
                self._raw_from,
                exit_point=exit_point,
                link_length=self.link_length,
                path_length=float(self.x_end[-1]),
                n_links=self.n,
                blend=EXIT_BLEND * self.link_length,
            )
            # The tail passes the exit at angle 0, N steps from where it started.
            self.released = self.n * self.circle.step
        self._release: list[float] = [] if self.schedule is None else self.schedule.release.tolist()
        # release[:N] falls towards the head, so its reverse rises: bisect counts the wound.
        self._rising: list[float] = self._release[: self.n][::-1]
        self._last = len(self.x_end) - 1
        self._circle_floats: tuple[list[float], list[float], list[float], float] | None = None
        # Wound slot k behind the first free joint is at phi + k step on the drum circle:
        # the step's asin and the (cos, sin) of k step are fixed per drum, so they are
        # tabulated once, for the batch's closure and for the rows below. Slot k is
        # c + cos(phi) A_k + sin(phi) B_k with A_k = r (cos(k step) e1 + sin(k step) e2) and
        # B_k = r (cos(k step) e2 - sin(k step) e1): row k holds A_k then B_k, as plain
        # floats for one length at a time.
        self._cos_k = np.ones(self.n + 1)
        self._sin_k = np.zeros(self.n + 1)
        self._wound_rows: list[list[float]] = []
        if self.circle is not None:
            self._circle_floats = (
                self.circle.center.tolist(),
                self.circle.e1.tolist(),
                self.circle.e2.tolist(),
                float(self.circle.radius),
            )
            k_step = np.arange(self.n + 1) * self.circle.step
            self._cos_k, self._sin_k = np.cos(k_step), np.sin(k_step)
            r, e1, e2 = self.circle.radius, self.circle.e1, self.circle.e2
            ck, sk = self._cos_k[:, None], self._sin_k[:, None]
            slot_a, slot_b = r * (ck * e1 + sk * e2), r * (ck * e2 - sk * e1)
            self._wound_rows = np.hstack([slot_a, slot_b]).tolist()
        self._blend_rows: list[list[float]] = (
            [] if self.schedule is None else self.schedule.offset.tolist()
        )

    def wound(self, head_lengths: np.ndarray) -> np.ndarray:
        """Joints still on the drum: joint j leaves when L_H reaches its release length."""
        h = np.asarray(head_lengths, dtype=float)
        if self.schedule is None:
            return np.zeros(h.shape, int)
        return self.schedule.wound(h)

    def raw(self, head_lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Algorithm 2 as printed for lengths (T,): windows (T,), taus (T, N + 1), joints."""
        return self._raw(np.asarray(head_lengths, dtype=float))

    def _raw(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Algorithm 2 for lengths (T,): window index, taus (T, N + 1), joints (T, N + 1, 3)."""
        w = self._window(h)
        taus = np.empty(h.shape + (self.n + 1,))
        joints = np.empty(h.shape + (self.n + 1, 3))
        for part in self._parts(len(h)):
            self._raw_into(h[part], w[part], taus[part], joints[part])
        return w, taus, joints

    def _window(self, h: np.ndarray) -> np.ndarray:
        """The window answering each length: the first whose x_end reaches it."""
        return np.minimum(np.searchsorted(self.x_end, h, side="left"), len(self.x_end) - 1)

    def _parts(self, size: int) -> list[slice]:
        """Slices of at most ``BATCH_ELEMENTS // (N + 1)`` lengths covering ``size``.

        A batch is computed part by part so that its (lengths, N + 1) temporaries stay
        bounded: they are reused from the allocator's free list, where whole-batch
        temporaries cost fresh pages on every call.
        """
        step = max(64, BATCH_ELEMENTS // (self.n + 1))
        return [slice(lo, lo + step) for lo in range(0, size, step)]

    def _raw_into(self, h: np.ndarray, w: np.ndarray, taus: np.ndarray, joints: np.ndarray) -> None:
        """Algorithm 2 for a part of a batch, written into its ``taus`` and ``joints``."""
        n = self.n
        if h.shape == (1,):  # one length (a drag frame's): plain floats, the same operations
            taus[0] = self._one_raw(float(h[0]), int(w[0]))
        else:
            rows = np.empty((n + 1,) + h.shape)  # joint-major: a step of the recursion a row
            rows[n] = (h - self.x_start[w]) / self.link_length  # line 7
            cos, sin2 = self.cos_t[:, w], self.sin2_t[:, w]
            with np.errstate(invalid="ignore"):
                for j in range(n - 1, -1, -1):  # lines 9-12, vectorised over the lengths
                    t = rows[j + 1]
                    rows[j] = 1.0 - t * cos[j] - np.sqrt(1.0 - t * t * sin2[j])
            taus[...] = rows.T
        self._place(w, taus, joints)

    def _place(self, w: np.ndarray, taus: np.ndarray, joints: np.ndarray) -> None:
        """Line 10, Eq. (4): joints = start + tau diff of each joint's unit, in place.

        One coordinate at a time from (T, N + 1) gathers: the same operations as
        ``start[w] + taus[..., None] * diff[w]``, so the same bits, with no
        (T, N + 1, 3) temporaries.
        """
        for c in range(3):
            value = np.take(self._diff_xyz[c], w, axis=0)
            value *= taus
            value += np.take(self._start_xyz[c], w, axis=0)
            joints[..., c] = value

    def _one_raw(self, head_length: float, w: int) -> np.ndarray:
        """(N + 1,) :meth:`_raw_into`'s taus for one length in window ``w``, bit for bit.

        On arrays of one length numpy's per-call overhead was 0.6 ms of a
        100-link drag frame; the same operations on floats take a tenth of it.
        """
        n = self.n
        cos = self.cos_t[:, w].tolist()
        sin2 = self.sin2_t[:, w].tolist()
        t = (head_length - float(self.x_start[w])) / self.link_length  # line 7
        taus = [0.0] * (n + 1)
        taus[n] = t
        sqrt, nan = math.sqrt, math.nan
        for j in range(n - 1, -1, -1):  # lines 9-12
            root = 1.0 - t * t * sin2[j]
            t = 1.0 - t * cos[j] - sqrt(root) if root >= 0.0 else nan  # NaN as numpy's sqrt
            taus[j] = t
        return np.array(taus)

    def _raw_from(self, head_length: float, first: int) -> list[list[float]]:
        """Algorithm 2's joints ``first..N`` at one head length, in plain floats."""
        x_end, x_start, cos_rows = self._plain()
        w = min(bisect.bisect_left(x_end, head_length), len(x_end) - 1)
        start, diff = self._start_rows[w], self._diff_rows[w]
        t = (head_length - x_start[w]) / self.link_length
        cos = cos_rows[w]
        out = []
        for j in range(self.n, first - 1, -1):
            if j < self.n:
                c = cos[j]
                root = 1.0 - t * t * (1.0 - c * c)
                t = 1.0 - t * c - math.sqrt(root if root > 0.0 else 0.0)
            s, d = start[j], diff[j]
            out.append([s[0] + t * d[0], s[1] + t * d[1], s[2] + t * d[2]])
        return out[::-1]

    def _plain(self) -> tuple[list, list, list]:
        """The windows as Python lists, for the plain-float answers."""
        if self._lists is None:
            self._start_rows = self.start.tolist()
            self._diff_rows = self.diff.tolist()
            self._lists = (
                self.x_end.tolist(),
                self.x_start.tolist(),
                self.windows.cos_theta.tolist(),
            )
        return self._lists

    def batch(self, head_lengths: np.ndarray) -> Answer:
        """Answer (T,) lengths inside the windows' span, vectorised part by part."""
        h = np.asarray(head_lengths, dtype=float)
        size, n = h.shape[0], self.n
        w, wound = self._window(h), self.wound(h)
        taus, joints = np.empty((size, n + 1)), np.empty((size, n + 1, 3))
        valid, bad = np.empty(size, bool), np.empty(size, np.intp)
        rotation, feasible = np.full(size, np.nan), np.ones(size, bool)
        for part in self._parts(size):
            self._raw_into(h[part], w[part], taus[part], joints[part])
            if self.schedule is not None:
                self.schedule.free_body(joints[part], h[part])
            valid[part], bad[part] = _on_lines(taus[part], wound[part])
            if self.circle is not None:
                rotation[part], feasible[part] = _close_on_drum(
                    joints[part], wound[part], self.circle, self.released, self._cos_k, self._sin_k
                )
        return Answer(joints, w, taus, wound, rotation, valid, bad, feasible)

    def single(self, head_length: float) -> np.ndarray | None:
        """Joint points (N + 1, 3) for one length; None if not exact (the batch says why).

        :meth:`batch`'s arithmetic operation for operation (so the taus and the
        free joints equal its answer bit for bit; wound joints agree to rounding,
        a few 1e-13 mm on the bundled drums), but on Python floats with the
        windows and the drum tabulated once: on (N + 1, 3) arrays numpy's
        per-call overhead is most of the cost.
        """
        if self._lists is None:
            self._plain()
        x_end, x_start, cos_rows = self._lists  # type: ignore[misc]
        h = head_length
        n = self.n
        w = bisect.bisect_left(x_end, h)
        if w > self._last:
            w = self._last
        # Joints still wound: those with r_j > L_H (as ExitSchedule.wound).
        m = n - bisect.bisect_right(self._rising, h) if self._rising else 0
        t = (h - x_start[w]) / self.link_length  # Algorithm 2, line 7
        taus = [0.0] * (n + 1)
        taus[n] = t
        cos = cos_rows[w]
        sqrt, low, high = math.sqrt, -TAU_TOL, 1.0 + TAU_TOL
        for j in range(n - 1, -1, -1):  # lines 9-12
            c = cos[j]
            root = 1.0 - t * t * (1.0 - c * c)
            if root >= 0.0:
                t = 1.0 - t * c - sqrt(root)
            elif j >= m:
                return None  # the circle misses the control line (the batch's NaN)
            else:
                t = math.nan  # a wound joint: replaced on the drum below, as in the batch
            # Free joints must stay on their units (_on_line; the tail may lie behind its own).
            if j >= m and not ((t >= low or j == 0) and t <= high):
                return None
            taus[j] = t
        # Joints in one flat list: numpy builds (N + 1, 3) from it twice as fast as from rows.
        start, diff = self._start_rows[w], self._diff_rows[w]
        out = [0.0] * (3 * n + 3)
        for j in range(m, n + 1):  # line 10, Eq. (4); wound joints are placed below
            s, d, tj = start[j], diff[j], taus[j]
            k = 3 * j
            out[k], out[k + 1], out[k + 2] = s[0] + tj * d[0], s[1] + tj * d[1], s[2] + tj * d[2]
        if self.schedule is not None:
            self._blend_single(out, h, m)
        if not m:
            return np.array(out).reshape(n + 1, 3)
        phi = self._behind_single(out, m)
        if phi is None:
            return None  # the wound part cannot be closed on the drum (the batch says why)
        # Wound joint i sits at phi + (m - 1 - i) step on the circle: the precomputed
        # c + cos(phi) A_k + sin(phi) B_k, in floats (numpy's elementwise operations are
        # these, so the bits are those of the array expression it replaced). The batch
        # rotates the slot angles instead: the two agree to rounding (tests/test_scp_paths).
        assert self._circle_floats is not None  # joints are wound only on a drum
        cp, sp = math.cos(phi), math.sin(phi)
        c0, c1, c2 = self._circle_floats[0]
        rows = self._wound_rows
        for i in range(m):
            a0, a1, a2, b0, b1, b2 = rows[m - 1 - i]
            k = 3 * i
            out[k], out[k + 1], out[k + 2] = (
                c0 + cp * a0 + sp * b0,
                c1 + cp * a1 + sp * b1,
                c2 + cp * a2 + sp * b2,
            )
        return np.array(out).reshape(n + 1, 3)

    def _blend_single(self, out: list[float], h: float, m: int) -> None:
        """:meth:`ExitSchedule.body` at one length, in place (``_blend``'s operations).

        r_j falls with j, so the joints still fading (r_j <= L_H < r_j + blend) are
        m, m + 1, ... up to the first that is not; they are blended head first.
        """
        assert self.schedule is not None
        blend, big_l = self.schedule.blend, self.link_length
        release, offsets = self._release, self._blend_rows
        top = m
        while top < self.n and h < release[top] + blend:
            top += 1
        for j in range(top - 1, m - 1, -1):
            x = min(max((h - release[j]) / blend, 0.0), 1.0)
            fade = 1.0 - x * x * (3.0 - 2.0 * x)
            o, k = offsets[j], 3 * j
            ax, ay, az = out[k + 3], out[k + 4], out[k + 5]
            d0 = out[k] + fade * o[0] - ax
            d1 = out[k + 1] + fade * o[1] - ay
            d2 = out[k + 2] + fade * o[2] - az
            norm = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            out[k], out[k + 1], out[k + 2] = (
                ax + big_l * d0 / norm,
                ay + big_l * d1 / norm,
                az + big_l * d2 / norm,
            )

    def _behind_single(self, out: list[float], m: int) -> float | None:
        """:meth:`DrumCircle.behind` for the first free joint ``m``; None where it has no root.

        |c + r u(phi) - P_m| = L, the root towards the tail, in plain floats.
        """
        assert self._circle_floats is not None  # joints are wound only on a drum
        (cx, cy, cz), (u0, u1, u2), (v0, v1, v2), r = self._circle_floats
        big_l = self.link_length
        rx, ry, rz = out[3 * m] - cx, out[3 * m + 1] - cy, out[3 * m + 2] - cz
        a1 = rx * u0 + ry * u1 + rz * u2
        a2 = rx * v0 + ry * v1 + rz * v2
        q = (r * r + (rx * rx + ry * ry + rz * rz) - big_l * big_l) / (2.0 * r)
        rho = math.hypot(a1, a2)
        if rho == 0.0 or abs(q / rho) > 1.0 + ROUNDING_RTOL:
            return None
        return math.atan2(a2, a1) + math.acos(max(-1.0, min(1.0, q / rho)))


def _on_line(taus: np.ndarray, *, tail: bool = False) -> np.ndarray:
    """Whether joints lie on their units (tau in [0, 1]); the tail may also lie behind its unit.

    On dense paths Algorithm 2's trail can bend the tail unit so sharply that the
    tail joint must sit slightly behind the unit's start to stay a link from
    joint 1; it then continues straight back along that unit, as the body
    continues along its guide, and every link stays exact.
    """
    low = -np.inf if tail else -TAU_TOL
    return (taus >= low) & (taus <= 1.0 + TAU_TOL)


def _on_lines(taus: np.ndarray, wound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Whether each sample's free joints lie on their units, and the head-most that does not.

    Args:
        taus: (T, N + 1) Algorithm 2's coefficients.
        wound: (T,) joints still on the drum (their taus do not count).

    Returns:
        ``(valid, bad_joint)``: (T,) all free joints on their units; the head-most
        joint off its unit, or -1.
    """
    n = taus.shape[1] - 1
    free = np.arange(n + 1)[None, :] >= wound[:, None]
    off_line = ~np.column_stack([_on_line(taus[:, :1], tail=True), _on_line(taus[:, 1:])]) & free
    valid = ~off_line.any(axis=1)
    return valid, np.where(valid, -1, n - np.argmax(off_line[:, ::-1], axis=1))


def _close_on_drum(
    joints: np.ndarray,
    wound: np.ndarray,
    circle: DrumCircle,
    release_rotation: float,
    cos_i: np.ndarray,
    sin_i: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Move wound joints onto the drum circle in place; return drum rotation and feasibility.

    The m wound joints of a sample sit one step apart behind the first free joint, the
    tail at psi = phi + (m - 1) step and joint i at psi - i step. With ``cos_i``,
    ``sin_i`` the (N + 1,) cos and sin of i step (tabulated by :class:`Query`), every
    sample's slots are one broadcast rotation of (cos psi, sin psi): dense (T, N + 1)
    arithmetic, where gathering slot indices per wound joint cost three times as much.
    """
    n = joints.shape[1] - 1
    rotation = np.full(joints.shape[0], release_rotation)
    feasible = np.ones(joints.shape[0], bool)
    on = np.flatnonzero(wound > 0)
    if not on.size:
        return rotation, feasible
    m = wound[on]
    phi, feasible[on] = circle.behind(joints[on, m])
    psi = phi + (m - 1) * circle.step  # the tail's slot
    column = np.arange(n + 1)
    cos_psi, sin_psi = np.cos(psi)[:, None], np.sin(psi)[:, None]
    cos_slot = cos_psi * cos_i + sin_psi * sin_i  # cos(psi - i step)
    sin_slot = sin_psi * cos_i - cos_psi * sin_i  # sin(psi - i step)
    wound_joint = column[None, :] < m[:, None]
    every = on.size == joints.shape[0]
    part = joints if every else joints[on]
    r_e1, r_e2 = circle.radius * circle.e1, circle.radius * circle.e2
    for c in range(3):  # c + r cos e1 + r sin e2, one coordinate at a time
        value = cos_slot * r_e1[c]
        value += sin_slot * r_e2[c]
        value += circle.center[c]
        np.copyto(part[..., c], value, where=wound_joint)
    if not every:
        joints[on] = part
    # The tail's slot started N steps from the exit; the rotation is how far it moved.
    rotation[on] = n * circle.step - psi
    return rotation, feasible


def validate_lengths(head_lengths: np.ndarray, path_length: float) -> np.ndarray:
    """Which head lengths are finite and inside [0, path_length] (to 1e-9 relative)."""
    tol = LENGTH_RTOL * max(path_length, 1.0)
    h = np.asarray(head_lengths, dtype=float)
    return np.isfinite(h) & (h >= -tol) & (h <= path_length + tol)
