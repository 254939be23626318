"""The exit hand-over: how the physical body leaves a drum, continuous and exact.

Algorithm 2 slides the wound joints along the drum's chords (inside the
circle) and, where a control line is shorter than a link, its joints no
longer pass through the exit point E = path[0] but cut the corner between
the drum and the path. The physical body does neither: wound joints lie on
the drum circle one chord L apart, and every joint leaves the drum at E.

The hand-over rule, with A_j(L_H) Algorithm 2's joints and P_j the physical
ones (P_N = A_N, the head, always on the path):

* Joint j is on the drum until its release length r_j, the first L_H after
  r_{j+1} at which |P_{j+1} - E| = L (so a wound joint, kept on the circle
  one link behind P_{j+1}, is then exactly at E); r_N = 0.
* At the release, Algorithm 2 has joint j at A_j(r_j), off the exit by
  o_j = E - A_j(r_j) (zero when the lines near the drum are whole links).
  Over the next ``blend`` of head travel that offset fades out with the
  smoothstep s = 3x^2 - 2x^3, x = (L_H - r_j) / blend:

      P_j = P_{j+1} + L * unit(A_j + (1 - s) o_j - P_{j+1}).

  At the release P_j = E exactly, and once s = 1 (and the joints ahead have
  converged) P_j = A_j: the free body is Algorithm 2's again.
* Joints j < m (those not yet released) lie on the circle one chord apart
  behind P_m, the first free joint.

Every link is L long by construction, the wound joints are on the circle,
joint j passes through E at r_j, and the body is continuous in L_H (C^1 inside
each blend). The rule is causal: r_j and o_j depend only on the body up to
r_j, so control points appended ahead of the head never move the body
already computed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from scdm.tolerances import RELEASE_RTOL

RawJoints = Callable[[np.ndarray], np.ndarray]
"""Algorithm 2's joint points (T, N + 1, 3) for head lengths (T,)."""

RawFrom = Callable[[float, int], list[list[float]]]
"""Algorithm 2's joints ``first..N`` at one head length, as plain floats (for root finding)."""

EXIT_BLEND = 0.5
"""Head travel, in links, over which a released joint converges on Algorithm 2's free body:
long enough that the fade adds little speed (the miss is at most tens of mm), short enough
that the body is Algorithm 2's again half a link after each release."""


@dataclasses.dataclass(frozen=True)
class ExitSchedule:
    """When each joint leaves the drum and how far Algorithm 2 then had it from the exit.

    Attributes:
        release: (N + 1,) r_j, the head length at which joint j passes the
            exit; ``release[N] = 0``; ``inf`` for joints that do not leave on
            this path.
        offset: (N + 1, 3) o_j = E - A_j(r_j), Algorithm 2's miss of the exit
            at the release (zero where ``release`` is infinite).
        blend: head travel (mm) over which a released joint's offset fades out.
        exit_point: (3,) E, where the body leaves the drum (path[0]).
        link_length: L.
    """

    release: np.ndarray
    offset: np.ndarray
    blend: float
    exit_point: np.ndarray
    link_length: float

    @property
    def n_links(self) -> int:
        return len(self.release) - 1

    def wound(self, head_lengths: np.ndarray) -> np.ndarray:
        """Joints still on the drum at each head length (T,): those with r_j > L_H."""
        h = np.asarray(head_lengths, dtype=float)
        # release[:N] is decreasing, so the count is a search from the right.
        rising = self.release[: self.n_links][::-1]
        return self.n_links - np.searchsorted(rising, h, side="right")

    def breakpoints(self) -> np.ndarray:
        """Head lengths where the body's velocity jumps: the releases.

        (A blend's end is C^1, the smoothstep's slope being zero there, so it
        is no kink.)
        """
        return np.unique(self.release[np.isfinite(self.release)])

    def free_body(self, joints: np.ndarray, head_lengths: np.ndarray) -> None:
        """Make the free part of Algorithm 2's joints physical, in place.

        Args:
            joints: (T, N + 1, 3) Algorithm 2's joints at ``head_lengths``; on
                return their free part is physical (joints still wound hold
                Algorithm 2's values: place them on the drum afterwards).
            head_lengths: (T,) head lengths.
        """
        h = np.asarray(head_lengths, dtype=float)
        # Head first: joint j is blended towards joint j + 1, already physical, from its
        # own raw value, which is still in place because column j is written last.
        for j in range(self.n_links - 1, -1, -1):
            rows = np.flatnonzero((h >= self.release[j]) & (h < self.release[j] + self.blend))
            if rows.size:
                joints[rows, j] = self._blend(joints[rows, j + 1], joints[rows, j], h[rows], j)

    def point(self, raw: list[list[float]], head_length: float, first: int) -> list[float]:
        """Physical joint ``first`` from Algorithm 2's joints ``first..N`` (plain floats)."""
        n, big_l, h = self.n_links, self.link_length, head_length
        ahead = raw[-1]
        for j in range(n - 1, first - 1, -1):
            a = raw[j - first]
            r = float(self.release[j])
            if r <= h < r + self.blend:
                x = (h - r) / self.blend
                fade = 1.0 - x * x * (3.0 - 2.0 * x)
                o = self.offset[j]
                d = [a[i] + fade * float(o[i]) - ahead[i] for i in range(3)]
                scale = big_l / math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
                ahead = [ahead[i] + scale * d[i] for i in range(3)]
            else:
                ahead = a
        return ahead

    def _blend(self, ahead: np.ndarray, raw: np.ndarray, h: np.ndarray, j: int) -> np.ndarray:
        x = np.clip((h - self.release[j]) / self.blend, 0.0, 1.0)
        fade = 1.0 - x * x * (3.0 - 2.0 * x)
        toward = raw + fade[:, None] * self.offset[j] - ahead
        return ahead + self.link_length * toward / np.linalg.norm(toward, axis=1)[:, None]


def exit_schedule(
    raw: RawJoints,
    raw_from: RawFrom,
    *,
    exit_point: np.ndarray,
    link_length: float,
    path_length: float,
    n_links: int,
    blend: float,
) -> ExitSchedule:
    """Find every joint's release length and offset (see the module docstring).

    The distance |P_{j+1} - E| is sampled every L / 16 of head travel to find
    the first crossing of L after r_{j+1}, then the crossing is refined by
    the Illinois method (a bracketed secant) on the exact body.
    """
    e = np.asarray(exit_point, dtype=float)
    big_l = float(link_length)
    n = int(n_links)
    release = np.full(n + 1, np.inf)
    release[n] = 0.0
    offset = np.zeros((n + 1, 3))
    schedule = ExitSchedule(release, offset, float(blend), e, big_l)
    grid = np.linspace(0.0, path_length, max(2, math.ceil(16.0 * path_length / big_l) + 1))
    raw_grid = raw(grid)
    body_grid = raw_grid.copy()
    for j in range(n - 1, -1, -1):
        ahead = body_grid[:, j + 1]
        gap = np.linalg.norm(ahead - e, axis=1) - big_l
        after = np.flatnonzero((grid > release[j + 1]) & (gap >= 0.0))
        if not after.size:
            break
        g = int(after[0])
        lo = max(float(grid[g - 1]), float(release[j + 1]))

        def miss(x: float, j: int = j) -> float:
            return _distance(schedule.point(raw_from(x, j + 1), x, j + 1), e) - big_l

        r = _illinois(miss, lo, float(grid[g]), tol=RELEASE_RTOL * big_l)
        release[j] = r
        offset[j] = e - np.array(raw_from(r, j)[0])
        inside = np.flatnonzero((grid >= r) & (grid < r + blend))
        if inside.size:
            body_grid[inside, j] = schedule._blend(
                body_grid[inside, j + 1], raw_grid[inside, j], grid[inside], j
            )
    return schedule


def _distance(a: list[float], b: np.ndarray) -> float:
    return math.sqrt(sum((a[i] - float(b[i])) ** 2 for i in range(3)))


def _illinois(f: Callable[[float], float], a: float, b: float, *, tol: float) -> float:
    """A root of f in [a, b] with f(a) < 0 <= f(b) (the Illinois variant of regula falsi)."""
    fa, fb = f(a), f(b)
    if fa >= 0.0:
        return a
    side = 0
    c = b
    for _ in range(100):
        c = b - fb * (b - a) / (fb - fa)
        fc = f(c)
        if abs(fc) < tol or b - a < tol:
            break
        if fc > 0.0:
            b, fb = c, fc
            if side == 1:
                fa *= 0.5
            side = 1
        else:
            a, fa = c, fc
            if side == -1:
                fb *= 0.5
            side = -1
    return c
