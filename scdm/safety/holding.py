"""Where the solver's own body goes beyond the paper's blocks: the pieces that hold it.

The paper's region (Section II-B) holds every chord between neighbouring
control lines. The body the solver returns is not always such a chord:
Algorithm 2's later windows run on the *trail* of earlier joints, which cuts
the corners of the control polygon; the wound joints ride the drum's arc,
outside its chords; and near the exit the hand-over of
:mod:`scdm.scp.handover` blends each released joint back onto Algorithm 2's.
:func:`body_sweep` returns triangles that, grown by their own margin (then by
the body's radius, as the blocks are), contain every link the solver can
output for the path:

* Algorithm 2's links. In window w, joints j and j + 1 move monotonically
  along the window's units j and j + 1 (Eq. 4; Eq. 8 keeps tau increasing in
  the head's), so while link j is Algorithm 2's (from joint j's settling on)
  it is a chord between two segments of one plane: it lies in their convex
  quadrilateral, exactly (margin 0). The tail, which may continue behind its
  unit, extends its segment along the unit. Quadrilaterals already inside a
  block are dropped.
* The wound links, chords of the drum circle one step long. For a grid of
  angles Delta apart, the chord's ends between two grid chords lie on arcs
  of angle Delta: the quadrilateral of the two grid chords holds it within
  the arc's sagitta r (1 - cos(Delta / 2)), its margin.
* While a joint is released and blends, its two links are sampled every
  L / :data:`SAMPLES_PER_LINK` of head travel and covered, :data:`GROUP`
  samples at a time, by a triangle whose margin bounds how far the link
  strays from it (see :func:`_exit_links`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np

from scdm.safety.kernels import point_triangle_distance

if TYPE_CHECKING:
    from scdm.scp.solver import SlidingControlPoints

SAMPLES_PER_LINK = 256
"""Head-length samples per link of head travel where a released joint blends."""
COARSE = 64
"""Samples per piece of a blending link where it moves nearly straight (L / 4 of head travel)."""
GROUP = 16
"""Samples per piece of a blending link where it does not (L / 16 of head travel)."""
DRUM_GRID = 4
"""Grid angles per drum step for the wound links (margin r (1 - cos(step / 8)))."""
BATCH = 4096
"""Pieces handled per batch when finding and measuring their blocks: temporaries that stay
in the cache (whole arrays of 20,000 pieces made each operation wait on memory)."""
CANDIDATE_BLOCKS = 6
"""Blocks (nearest by centre) checked for holding a piece."""
ABSORB = 0.005
"""Share of L up to which a block grows to hold a piece rather than the piece being kept:
Algorithm 2's trail strays from the polygon by that little after a slightly short line."""
GROWTH_STEP = 1e-4
"""Share of L to which a block's growth is rounded up: an edit that moves the trail behind it
by less (its ripples fade over the next windows) leaves the block's shell as it was."""
MAX_PIECES = 1000
"""At most this many pieces are kept beside the blocks; the rest grow their blocks instead."""
MAX_MARGIN = 0.005
"""Share of L above which a blending link's piece is split into shorter ones."""


@dataclasses.dataclass(frozen=True, eq=False)
class Sweep:
    """Every piece a body sweeps, before absorption, with where it is held: what an edit reuses.

    Attributes:
        pieces: (P, 3, 3) the pieces' triangles.
        blocks: (B, 3, 3) the blocks they were measured against.
        near: (P, k) each piece's candidate blocks, nearest centre first.
        reach: (P,) the distance from its centre to the last candidate's centre.
        best: (P,) the column of ``near`` that holds it with the least growth.
        dist: (P,) its farthest corner's distance to that block.
        runner: (P,) a lower bound of the other candidates' distances (the runner-up's).
        tails: each window's least tail tau, keyed by the window's content.
        order: (P,) a lower bound of the gaps between consecutive candidate centre
            distances, the first block beyond the candidates included (inf when every
            block is a candidate): how far the centre may move with the same candidates.
    """

    pieces: np.ndarray
    blocks: np.ndarray
    near: np.ndarray
    reach: np.ndarray
    best: np.ndarray
    dist: np.ndarray
    runner: np.ndarray
    order: np.ndarray
    tails: dict[bytes, float] = dataclasses.field(default_factory=dict)

    @property
    def holder(self) -> np.ndarray:
        """(P,) the block that holds each piece with the least growth (``dist`` + margin)."""
        return self.near[np.arange(len(self.pieces)), self.best]


def body_sweep(
    solver: SlidingControlPoints, blocks: np.ndarray, *, previous: Sweep | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Sweep | None]:
    """Pieces that hold every link the solver outputs: (P, 3, 3), margins (P,), block growth (B,).

    A piece that one of its nearest blocks holds once grown by at most
    :data:`ABSORB` L is absorbed: that block grows instead (``growth``). So
    are all but the :data:`MAX_PIECES` pieces that need the most growth
    (long robots on long paths sweep very many), which keeps the region's
    size, and its display, bounded at a cost in tightness only.

    ``previous`` (the sweep before an edit) lends its holders to the pieces
    the edit left as they were: Algorithm 2's windows before the first moved
    point are unchanged, and so are those once the trail has forgotten it.
    The result is the same as without it. The fourth value is this sweep.
    """
    tails = _tail_reach(solver, None if previous is None else previous.tails)
    parts = [_window_quads(solver, tails[0]), _wound_quads(solver), _exit_links(solver)]
    pieces = np.concatenate([p for p, _ in parts])
    margins = np.concatenate([m for _, m in parts])
    growth = np.zeros(len(blocks))
    if not len(pieces):
        return pieces, margins, growth, None
    sweep = dataclasses.replace(_nearest_holders(pieces, blocks, previous), tails=tails[1])
    need = sweep.dist + margins
    block = sweep.holder
    absorbed = need <= ABSORB * solver.link_length
    kept = np.flatnonzero(~absorbed)
    if kept.size > MAX_PIECES:
        absorbed[kept[np.argsort(need[kept])[: kept.size - MAX_PIECES]]] = True
    np.maximum.at(growth, block[absorbed], np.maximum(need[absorbed], 0.0))
    step = GROWTH_STEP * solver.link_length
    growth = np.maximum(np.ceil(growth / step) * step, growth)  # up: still holds its pieces
    return pieces[~absorbed], margins[~absorbed], growth, sweep


def _quads(a0: np.ndarray, a1: np.ndarray, b1: np.ndarray, b0: np.ndarray) -> np.ndarray:
    """The convex quadrilaterals (a0, a1, b1, b0) (Q, 3) each as two triangles (2Q, 3, 3)."""
    out = np.empty((len(a0), 2, 3, 3))
    for corner, (first, second) in enumerate(((a0, a0), (a1, b1), (b1, b0))):
        out[:, 0, corner] = first
        out[:, 1, corner] = second
    return out.reshape(-1, 3, 3)


def _window_quads(
    solver: SlidingControlPoints, tail_reach: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 2's links, window by window, as the quadrilaterals they sweep.

    ``tail_reach`` is :func:`_tail_reach`'s, window by window.
    """
    windows = solver.windows()
    n = solver.n_links
    start = np.repeat(windows.x_start[:, None], n, axis=1)  # (M, N): link j's first length
    schedule = solver.query().schedule
    if schedule is not None:
        settle = schedule.release[:n] + schedule.blend
        start = np.maximum(start, settle[None, :])
    used = start < windows.x_end[:, None]
    w, j = np.nonzero(used)
    if not w.size:
        return np.zeros((0, 3, 3)), np.zeros(0)
    query = solver.query(raw=True)
    # Each start is a window's x_start or a joint's settling length: at most M + N distinct
    # lengths, so the joints are computed once per length, not once per (window, link)
    # (200 links on 1000 control points: 180,000 pairs of 201 joints each, 870 MB).
    lengths, which = np.unique(np.concatenate([start[w, j], windows.x_end]), return_inverse=True)
    joints = query.raw(lengths)[2]
    lo, hi = which[: w.size], which[w.size :][w]
    a0, a1 = joints[lo, j], joints[hi, j]
    b0, b1 = joints[lo, j + 1], joints[hi, j + 1]
    # Per length and joint: a corner's three numbers are finite.
    finite = np.asarray(np.isfinite(joints).all(axis=2))
    a0_finite = finite[lo, j]
    tail = np.flatnonzero(j == 0)
    if tail.size:
        control = windows.control
        reach = tail_reach[w[tail]]
        behind = reach < 0.0
        a0[tail] = np.where(
            behind[:, None],
            control[w[tail], 0] + reach[:, None] * (control[w[tail], 1] - control[w[tail], 0]),
            a0[tail],
        )
        a0_finite[tail[behind]] = True  # on its unit, behind it: control points are finite
    quads = _quads(a0, a1, b1, b0)
    # No configuration (NaN corners): nothing to hold. Each triangle is kept when its three
    # corners are finite, found from the joints' table, not from the 2Q x 9 numbers.
    both = a0_finite & finite[hi, j + 1]
    keep = np.stack([both & finite[hi, j], both & finite[lo, j + 1]], axis=1).reshape(-1)
    if not keep.all():
        quads = quads[keep]
    return quads, np.zeros(len(quads))


def _tail_reach(
    solver: SlidingControlPoints, known: dict[bytes, float] | None = None
) -> tuple[np.ndarray, dict[bytes, float]]:
    """(M,) the least tail tau in each window (< 0 where the tail goes behind its unit),
    and the same keyed by each window's content (its control points and span).

    A raw answer depends on its window alone, so a window found in ``known`` (an
    earlier sweep's, before an edit) has that value; only the others are solved.
    """
    windows = solver.windows()
    m = len(windows.x_start)
    keys = [
        windows.control[w].tobytes()
        + windows.x_start[w : w + 1].tobytes()
        + windows.x_end[w : w + 1].tobytes()
        for w in range(m)
    ]
    known = known or {}
    out = np.array([known.get(key, np.nan) for key in keys])
    todo = np.flatnonzero(np.isnan(out))
    if todo.size:
        frac = np.linspace(0.0, 1.0, 9)
        start, end = windows.x_start[todo], windows.x_end[todo]
        h = start[:, None] + frac[None, :] * (end - start)[:, None]
        _, taus, _ = solver.query(raw=True).raw(np.clip(h.ravel(), 0.0, solver.path_length))
        tail = taus[:, 0].reshape(h.shape)
        out[todo] = np.minimum(np.nan_to_num(tail, nan=0.0).min(axis=1), 0.0)
    return out, dict(zip(keys, out.tolist(), strict=True))


def _wound_quads(solver: SlidingControlPoints) -> tuple[np.ndarray, np.ndarray]:
    """The wound links: quadrilaterals between drum chords on a grid of angles."""
    drum = solver.drum
    if drum is None or solver.n_links < 2:
        return np.zeros((0, 3, 3)), np.zeros(0)
    circle = solver.query().circle
    assert circle is not None  # a drum solver's physical query has its circle
    step = circle.step
    delta = step / DRUM_GRID
    phi = np.arange((solver.n_links - 1) * DRUM_GRID + 1) * delta
    near, far = circle.points(phi), circle.points(phi + step)
    quads = _quads(near[:-1], near[1:], far[1:], far[:-1])
    margin = circle.radius * (1.0 - math.cos(delta / 2.0))
    return quads, np.full(len(quads), margin)


def _exit_links(solver: SlidingControlPoints) -> tuple[np.ndarray, np.ndarray]:
    """Links while released joints blend, as triangles with margins.

    Over a group of samples t0..t1, joint j stays within e_j of its chord
    J_j(t0) J_j(t1) (measured on the samples, plus the curve's bulge between
    samples, bounded by a quarter of its largest second difference), so link
    j lies in the tetrahedron of the two chords grown by max(e_j, e_{j+1});
    that tetrahedron lies within the height of its fourth corner of the
    triangle of the other three. Groups of :data:`COARSE` samples are split
    into groups of :data:`GROUP` where their margin exceeds :data:`MAX_MARGIN`.
    """
    schedule = solver.query().schedule
    if schedule is None:
        return np.zeros((0, 3, 3)), np.zeros(0)
    n, big_l = solver.n_links, solver.link_length
    release = schedule.release
    settle = release[:n] + schedule.blend
    # Blending goes on to the path's end while some joint has not settled.
    end = float(settle.max()) if np.isfinite(settle).all() else solver.path_length
    end = min(end, solver.path_length)
    count = COARSE * max(1, math.ceil(SAMPLES_PER_LINK * end / big_l / COARSE)) + 1
    h = np.linspace(0.0, end, count)
    answer = solver.query().batch(h)
    ok = answer.valid & answer.drum_feasible
    joints = np.where(ok[:, None, None], answer.joints, np.nan)  # NaN: no configuration
    second = np.zeros(joints.shape[:2])
    second[1:-1] = np.linalg.norm(joints[2:] - 2.0 * joints[1:-1] + joints[:-2], axis=2)
    # Link j is not Algorithm 2's from joint j + 1's release until joint j settles.
    span = (release[1:], settle)
    coarse, coarse_m, cg, cj = _link_pieces(joints, h, second, span, COARSE)
    fine, fine_m, fg, fj = _link_pieces(joints, h, second, span, GROUP)
    split = coarse_m > MAX_MARGIN * big_l
    per = COARSE // GROUP
    wanted = np.zeros((count // GROUP + 1, n), bool)
    wanted[(cg[split, None] * per + np.arange(per)[None, :]).ravel(), np.repeat(cj[split], per)] = (
        True
    )
    use_fine = wanted[fg, fj]
    pieces = np.concatenate([coarse[~split], fine[use_fine]])
    margins = np.concatenate([coarse_m[~split], fine_m[use_fine]])
    # Groups with lengths that have no configuration: every other sample's link on its own.
    broken = ~np.isfinite(margins) | ~np.isfinite(pieces).all(axis=(1, 2))
    lone, lone_m = _lone_links(joints, h, span)
    return np.concatenate([pieces[~broken], lone]), np.concatenate([margins[~broken], lone_m])


def _lone_links(
    joints: np.ndarray, h: np.ndarray, span: tuple[np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Sampled links next to a length without configuration, each with half its joints' move."""
    bad = np.asarray(~np.isfinite(joints).all(axis=(1, 2)), dtype=bool)
    if not bad.any():
        return np.zeros((0, 3, 3)), np.zeros(0)
    near_bad = bad.copy()
    near_bad[1:] |= bad[:-1]
    near_bad[:-1] |= bad[1:]
    move = np.linalg.norm(np.diff(joints, axis=0), axis=2)
    move = np.where(np.isfinite(move), move, 0.0)
    near = np.maximum(np.vstack([move[:1], move]), np.vstack([move, move[-1:]]))
    first, last = span
    active = (h[:, None] >= first[None, :]) & (h[:, None] < last[None, :])
    active &= (near_bad & ~bad)[:, None]
    t, j = np.nonzero(active)
    a, b = joints[t, j], joints[t, j + 1]
    margins = 0.75 * np.maximum(near[t, j], near[t, j + 1])
    return np.stack([a, b, b], axis=1), margins


def _link_pieces(
    joints: np.ndarray,
    h: np.ndarray,
    second: np.ndarray,
    span: tuple[np.ndarray, np.ndarray],
    group: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pieces (G', 3, 3), margins, group and link indices for groups of ``group`` samples."""
    starts = np.arange(0, len(h) - 1, group)
    rows = starts[:, None] + np.arange(group + 1)[None, :]  # (G, group + 1) sample rows
    first, last = span
    active = (h[rows[:, -1], None] >= first[None, :]) & (h[rows[:, 0], None] < last[None, :])
    g, j = np.nonzero(active)
    # Only the joints of active links: (pairs, 2) joint indices j, j + 1.
    both = np.stack([j, j + 1], axis=1)
    path = joints[rows[g][:, :, None], both[:, None, :]]  # (pairs, group + 1, 2, 3)
    a0, a1 = path[:, 0, 0], path[:, -1, 0]
    b0, b1 = path[:, 0, 1], path[:, -1, 1]
    ends = path[:, [0, -1]]  # (pairs, 2, 2, 3)
    dev = point_triangle_distance(path, ends[:, None, 0], ends[:, None, 1], ends[:, None, 1]).max(
        axis=1
    )  # (pairs, 2): farthest sample of each joint from its chord
    dev += 0.25 * second[rows[g][:, :, None], both[:, None, :]].max(axis=1)
    margins = dev.max(axis=1) + point_triangle_distance(b0, a0, a1, b1)
    return np.stack([a0, a1, b1], axis=1), margins, g, j


def _nearest_holders(pieces: np.ndarray, blocks: np.ndarray, previous: Sweep | None) -> Sweep:
    """For each piece, the nearby block that needs the least growth to hold it, as a :class:`Sweep`.

    Distance to a block is convex, so a grown triangle lies in the grown
    block iff its corners do: the growth needed is its farthest corner's
    distance plus its margin.

    A piece keeps its holder from ``previous`` when none of its candidates
    moved, no moved block's centre came within its candidates' reach, and it
    is the same triangle or one that moved so little that a new search must
    find the same holder (:func:`_reusable`); only its distance is measured
    again then. The answer is the one a new search of every piece gives.
    """
    from scipy.spatial import KDTree  # here: scipy.spatial is slow to import

    k = min(CANDIDATE_BLOCKS, len(blocks))
    near = np.zeros((len(pieces), k), dtype=np.intp)
    reach = np.zeros(len(pieces))
    best = np.zeros(len(pieces), dtype=np.intp)
    dist = np.zeros(len(pieces))
    runner = np.zeros(len(pieces))
    order = np.zeros(len(pieces))
    new, old, shift = _reusable(pieces, blocks, previous)
    if previous is not None and new.size:
        near[new], best[new] = previous.near[old], previous.best[old]
        reach[new] = previous.reach[old] + shift
        runner[new] = previous.runner[old] - shift
        order[new] = previous.order[old] - 2.0 * shift
        dist[new] = previous.dist[old]
        moved = shift > 0.0
        rows = new[moved]
        dist[rows] = _farthest_corner(pieces[rows], blocks[near[rows, best[rows]]])
    unheld = np.ones(len(pieces), dtype=bool)
    unheld[new] = False
    todo = np.flatnonzero(unheld)  # as setdiff1d, without its sort of 100,000 rows
    if todo.size:
        wide = min(k + 1, len(blocks))
        found, nearest = KDTree(blocks.mean(axis=1)).query(pieces[todo].mean(axis=1), k=wide)
        found = np.asarray(found, dtype=float).reshape(todo.size, wide)
        near[todo] = np.asarray(nearest).reshape(todo.size, wide)[:, :k]
        reach[todo] = found[:, k - 1]
        # With every block a candidate (wide == k) only their order can change.
        order[todo] = np.diff(found, axis=1).min(axis=1) if wide > 1 else np.inf
        best[todo], dist[todo], runner[todo] = _search(pieces[todo], blocks, near[todo])
    return Sweep(pieces, blocks, near, reach, best, dist, runner, order)


def _reusable(
    pieces: np.ndarray, blocks: np.ndarray, previous: Sweep | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of ``pieces`` whose holder ``previous`` has, their rows there, and how far they moved.

    Pieces are aligned from the start (windows before the edit) and from the
    end (windows after it, shifted when the edit changed how many links some
    window sweeps), the nearer of the two taken. A piece that moved by ``d``
    (its farthest corner; its centre by no more) keeps its holder when its
    candidates cannot change (``2 d`` below :attr:`Sweep.order`) and no other
    candidate can become as near as the holder (its distance plus ``2 d``
    below :attr:`Sweep.runner`): distances to a triangle change by at most
    how far a point moves. Identical pieces (``d = 0``) always qualify.
    """
    empty = np.zeros(0, dtype=np.intp)
    if previous is None or previous.blocks.shape != blocks.shape:  # the same k, too
        return empty, empty, np.zeros(0)
    count, before = len(pieces), len(previous.pieces)
    n = min(count, before)
    # Bit for bit equal first, on views (no copies of the ~100,000 pieces).
    head = np.flatnonzero(_rows_equal(pieces[:n], previous.pieces[:n]))
    at_end = _rows_equal(pieces[count - n :], previous.pieces[before - n :])
    tail = count - n + np.flatnonzero(at_end)
    same = np.zeros(count, dtype=bool)
    same[head] = same[tail] = True
    old_of = np.full(count, -1, dtype=np.intp)
    old_of[tail] = tail - count + before
    old_of[head] = head
    # The others: the nearer alignment, and whether they moved little enough.
    rows = np.flatnonzero(~same)
    by_head = _moved_by(pieces, previous.pieces, rows, np.where(rows < before, rows, -1))
    tail_rows = rows - count + before
    by_tail = _moved_by(pieces, previous.pieces, rows, np.where(tail_rows >= 0, tail_rows, -1))
    old = np.where(by_tail < by_head, np.where(tail_rows >= 0, tail_rows, -1), rows)
    shift = np.minimum(by_head, by_tail)
    ok = np.isfinite(shift)
    rows, old, shift = rows[ok], old[ok], shift[ok]
    # Rounding of the distances (about 1e-13 of their size) must not decide: a margin.
    slack = 1e-9 * (1.0 + np.abs(previous.dist[old]) + previous.reach[old])
    ok = (2.0 * shift + slack < previous.order[old]) & (
        previous.dist[old] + 2.0 * shift + slack < previous.runner[old]
    )
    new = np.concatenate([np.flatnonzero(same), rows[ok]])
    old = np.concatenate([old_of[same], old[ok]])
    shift = np.concatenate([np.zeros(int(same.sum())), shift[ok]])
    moved = np.flatnonzero((blocks != previous.blocks).any(axis=(1, 2)))
    if moved.size:
        keep = ~(
            _candidate_moved(previous.near, moved, len(blocks))[old]
            | _moved_block_near(pieces, new, blocks[moved], previous.reach[old] + shift)
        )
        new, old, shift = new[keep], old[keep], shift[keep]
    return new, old, shift


def _rows_equal(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(P,) whether triangles ``a[p]`` and ``b[p]`` (P, 3, 3) are equal, number for number."""
    return ~_any_per_row(a.reshape(len(a), 9) != b.reshape(len(b), 9))


def _candidate_moved(near: np.ndarray, moved: np.ndarray, n_blocks: int) -> np.ndarray:
    """(P,) whether any of each piece's candidate blocks ``near`` (P, k) is one of ``moved``."""
    was_moved = np.zeros(n_blocks, dtype=bool)
    was_moved[moved] = True
    return _any_per_row(was_moved[near])


def _any_per_row(flags: np.ndarray) -> np.ndarray:
    """``flags.any(axis=1)`` for (P, k) flags, or-ed column by column.

    Reducing a few values per row costs numpy twice as much on 100,000 rows.
    """
    out = flags[:, 0].copy()
    for c in range(1, flags.shape[1]):
        out |= flags[:, c]
    return out


def _moved_block_near(
    pieces: np.ndarray, rows: np.ndarray, moved: np.ndarray, reach: np.ndarray
) -> np.ndarray:
    """(R,) whether a moved block's centre came within ``reach`` (R,) of piece ``rows``' centre.

    A moved block that came as near as a piece's candidates' reach may be one of
    them now. All pieces are first measured from the moved centres' mean: one
    farther than ``reach`` plus the centres' spread from it (with room for
    rounding) is farther than ``reach`` from each, by the triangle inequality; the
    few others are measured from each centre, as the test was written before.
    """
    centres = moved.mean(axis=1)
    hub = centres.mean(axis=0)
    spread = float(np.sqrt(np.einsum("mk,mk->m", centres - hub, centres - hub).max()))
    every = (pieces[:, 0] + pieces[:, 1] + pieces[:, 2]) / 3.0  # not mean: 4x slower
    from_hub = every - hub
    far2 = np.einsum("pk,pk->p", from_hub, from_hub)[rows]
    limit = reach * (1 + 1e-12) + 1e-9
    room = (limit + spread) * (1 + 1e-9) + 1e-6
    maybe = np.flatnonzero(far2 <= room * room)
    out = np.zeros(len(rows), dtype=bool)
    if not maybe.size:
        return out
    at = every[rows[maybe]]
    bound = limit[maybe] * limit[maybe]
    hit = np.zeros(maybe.size, dtype=bool)
    for centre in centres:  # a drag moves three: one pass each
        gap = at - centre
        hit |= np.einsum("pk,pk->p", gap, gap) <= bound
    out[maybe] = hit
    return out


def _moved_by(
    pieces: np.ndarray, before: np.ndarray, rows: np.ndarray, old: np.ndarray
) -> np.ndarray:
    """How far the corners of ``pieces[rows]`` moved from ``before[old]`` at most (inf: old < 0)."""
    out = np.full(len(rows), np.inf)
    has = np.flatnonzero(old >= 0)
    delta = pieces[rows[has]] - before[old[has]]
    moved2 = np.einsum("pck,pck->pc", delta, delta)
    # The farthest of the three corners, column by column (max(axis=1) costs twice as much).
    out[has] = np.sqrt(np.maximum(np.maximum(moved2[:, 0], moved2[:, 1]), moved2[:, 2]))
    return out


def _search(
    pieces: np.ndarray, blocks: np.ndarray, near: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per piece, the column of ``near`` (P, k) that holds it with the least growth, the
    distance from its farthest corner to that block (the growth less its margin), and a
    lower bound of the other candidates' distances.

    Candidates are tried nearest first; one whose lower bound
    (:class:`_BlockFloors`) is no less than the best so far cannot hold the
    piece with less growth and is skipped, which is nearly all of them (ties
    keep the nearer candidate, as trying them all does).
    """
    floor = _BlockFloors(blocks)
    best = np.zeros(len(pieces), dtype=np.intp)
    dist = np.empty(len(pieces))
    known = np.empty(near.shape)  # each candidate's distance, or its lower bound
    for start in range(0, len(pieces), BATCH):  # bounded temporaries for long robots
        sl = slice(start, start + BATCH)
        dist[sl] = known[sl, 0] = _farthest_corner(pieces[sl], blocks[near[sl, 0]])
        for c in range(1, near.shape[1]):
            known[sl, c] = floor(pieces[sl], near[sl, c])
            rows = start + np.flatnonzero(known[sl, c] < dist[sl])
            if not rows.size:
                continue
            d = known[rows, c] = _farthest_corner(pieces[rows], blocks[near[rows, c]])
            better = d < dist[rows]
            dist[rows[better]], best[rows[better]] = d[better], c
    known[np.arange(len(pieces)), best] = np.inf
    return best, dist, known.min(axis=1)


def _farthest_corner(pieces: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """(P,) the distance from each piece's farthest corner to its block (both (P, 3, 3)).

    :func:`~scdm.safety.kernels.point_triangle_distance` specialised to three
    points per triangle, in squared distances and with dot products written out
    (1.7 times faster on the many pieces an edit re-measures); a degenerate
    block acts as its segments, as there.

    Some 90 array operations per call: on the 20,000 pieces an edit re-measures
    their temporaries outgrow the cache and each operation waits on memory, so
    the pieces go :data:`BATCH` at a time (four times faster), each coordinate
    its own contiguous array (x, y, z of the corners; the same operations, so the
    same bits, at two thirds of the cost of strided components).
    """
    if len(pieces) <= BATCH:
        return _farthest_corner_batch(pieces, blocks)
    out = np.empty(len(pieces))
    for start in range(0, len(pieces), BATCH):
        sl = slice(start, start + BATCH)
        out[sl] = _farthest_corner_batch(pieces[sl], blocks[sl])
    return out


def _farthest_corner_batch(pieces: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """:func:`_farthest_corner` of one batch."""
    corners = _coordinates(pieces)  # (P, 3) per coordinate: the three corners
    a, b, c = (_coordinates(blocks[:, i, None]) for i in range(3))  # (P, 1) per coordinate
    e0, e1, e2 = _minus(b, a), _minus(c, a), _minus(c, b)
    d00, d01, d11, d22 = _dot3(e0, e0), _dot3(e0, e1), _dot3(e1, e1), _dot3(e2, e2)
    den = d00 * d11 - d01 * d01
    ok = den > 1e-20 * d00 * d11
    inv = np.where(ok, 1.0 / np.where(ok, den, 1.0), 0.0)
    w = _minus(corners, a)
    d20, d21 = _dot3(w, e0), _dot3(w, e1)
    v = (d11 * d20 - d01 * d21) * inv  # barycentric coordinates of the foot on the plane
    u = (d00 * d21 - d01 * d20) * inv
    inside = ok & (v >= 0.0) & (u >= 0.0) & (v + u <= 1.0)
    from_b = _minus(corners, b)
    edges = np.minimum(
        np.minimum(_to_segment2(w, e0, d00, d20), _to_segment2(w, e1, d11, d21)),
        _to_segment2(from_b, e2, d22, _dot3(from_b, e2)),
    )
    off = (w[0] - v * e0[0] - u * e1[0], w[1] - v * e0[1] - u * e1[1], w[2] - v * e0[2] - u * e1[2])
    squared = np.where(inside, np.minimum(_dot3(off, off), edges), edges)
    return np.sqrt(squared.max(axis=1))


_Coordinates = tuple[np.ndarray, np.ndarray, np.ndarray]
"""A field of 3-vectors as its x, y and z arrays."""


def _coordinates(points: np.ndarray) -> _Coordinates:
    """The x, y and z of ``points`` (..., 3), each a contiguous array."""
    return (
        np.ascontiguousarray(points[..., 0]),
        np.ascontiguousarray(points[..., 1]),
        np.ascontiguousarray(points[..., 2]),
    )


def _minus(p: _Coordinates, q: _Coordinates) -> _Coordinates:
    return (p[0] - q[0], p[1] - q[1], p[2] - q[2])


def _dot3(u: _Coordinates, v: _Coordinates) -> np.ndarray:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _to_segment2(
    w: _Coordinates, edge: _Coordinates, length2: np.ndarray, along: np.ndarray
) -> np.ndarray:
    """Squared distance from ``start + w`` to the segment from ``start`` along ``edge``."""
    t = np.clip(np.where(length2 > 0.0, along / np.where(length2 > 0.0, length2, 1.0), 0.0), 0, 1)
    off = (w[0] - t * edge[0], w[1] - t * edge[1], w[2] - t * edge[2])
    return _dot3(off, off)


class _BlockFloors:
    """Lower bounds of the farthest-corner distance from pieces to blocks, a few flops each.

    A point is no nearer a triangle than to its plane, nor than its distance
    to the triangle's centre less the centre's farthest corner. Both are
    shrunk by a millionth of the block's size for rounding; a block too thin
    for a reliable normal (sine of its angle below 1e-7) has no plane bound.
    """

    def __init__(self, blocks: np.ndarray) -> None:
        e1, e2 = blocks[:, 1] - blocks[:, 0], blocks[:, 2] - blocks[:, 0]
        n = np.cross(e1, e2)
        n2 = np.einsum("bk,bk->b", n, n)
        planar = n2 > 1e-14 * np.einsum("bk,bk->b", e1, e1) * np.einsum("bk,bk->b", e2, e2)
        self.unit = np.where(planar[:, None], n / np.sqrt(np.where(planar, n2, 1.0))[:, None], 0.0)
        self.origin = blocks[:, 0]
        self.center = blocks.mean(axis=1)
        self.reach = np.linalg.norm(blocks - self.center[:, None], axis=2).max(axis=1)
        self.slack = 1e-6 * np.maximum(self.reach, 1.0)

    def __call__(self, pieces: np.ndarray, block: np.ndarray) -> np.ndarray:
        """(P,) a lower bound of :func:`_farthest_corner` of ``pieces`` to blocks ``block``."""
        plane = np.abs(
            np.einsum("pck,pk->pc", pieces - self.origin[block, None], self.unit[block])
        ).max(axis=1)
        ball = np.linalg.norm(pieces - self.center[block, None], axis=2).max(axis=1)
        return np.maximum(plane, ball - self.reach[block]) - self.slack[block]
