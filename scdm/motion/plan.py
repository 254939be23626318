"""R-SCP: plan a motion that holds the limits (Algorithm 1 with one of two time scalings).

R-SCP: motion smoothing restriction (Algorithm 3) and restricted SCP following (Algorithm 1).

SCP (Algorithm 2) gives the joint points J(L_H) for any head sliding length;
R-SCP chooses *when* the head is where: it time-scales a head sliding
sequence so that every joint point's speed stays within v_max and its
acceleration within a_max (and, when asked, the planning-angle rates within
theirs), as checked on the control samples themselves
(:func:`scdm.motion.trajectory.finite_differences`), while keeping the motion as
short as it can: it slows down only where the body needs it and restores
the speed after.

Two methods: ``optimal`` (default, :mod:`scdm.motion.optimal`) and ``paper``
(Algorithms 1 and 3 as printed, :mod:`scdm.motion.paper`).

Why``optimal`` is the default: on the 21 scenes of ``scdm bench table1``
it leaves no speed or acceleration violation and its motion time is within
12% of toppra's lower bound on the time-optimal one (5% on average). The
paper's scheme leaves violations on 15 of the 21 (223 runs of samples) and
takes up to 9 times the optimal time (1.1 times in the median): Algorithm 3
acts only where a limit is already broken and spreads the excess forward in
time, so it slows down for a kink too late or too much, and a rate sequence
does not see the direction changes at kinks at all (only the exact check
and the lowered {C_i} catch them).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from scdm.errors import InputError, Problem
from scdm.motion.limits import (
    evaluate,
)
from scdm.motion.optimal import PathModel, optimal_heads
from scdm.motion.paper import paper_heads
from scdm.motion.sequences import HeadSequence, head_sequence
from scdm.motion.trajectory import MotionLimits, Trajectory, staggered_cables
from scdm.scene.bounds import limit_problems, plan_size_problems
from scdm.scene.scene_file import Scene
from scdm.scp.solver import SlidingControlPoints
from scdm.tolerances import TINY_MOTION

Method = Literal["optimal", "paper"]

# ============================================================================ public entry


def plan(
    scene: Scene | SlidingControlPoints,
    *,
    start: float | None = None,
    stop: float | None = None,
    limits: MotionLimits | None = None,
    method: Method = "optimal",
    k_max: int = 10,
) -> Trajectory:
    """Plan the motion from head sliding length ``start`` to ``stop`` with R-SCP.

    Args:
        scene: a scene (its solver and ``limits`` are used) or a solver.
        start: first head sliding length (mm); None for 0.
        stop: last head sliding length (mm); None for the path's end.
        limits: the limits; default the scene's (required with a bare solver).
        method: ``optimal`` (default) or ``paper`` (see the module docstring).
        k_max: iterations of Algorithm 1's limit-check loop.

    Raises:
        InputError: unusable input (a length off the path, bad limits).
    """
    solver, limits = _solver_and_limits(scene, limits)
    first = 0.0 if start is None else start
    last = solver.path_length if stop is None else stop
    speed = limits.head_speed or limits.v_max
    # Bounded work (scdm.scene.bounds): limits in range, and no more samples than allowed.
    problems = limit_problems(
        {"v_max": limits.v_max, "a_max": limits.a_max, "period": limits.period}
    )
    problems = problems or plan_size_problems(
        min(abs(last - first), solver.path_length),  # off the path: head_sequence says so
        v_max=min(speed, limits.v_max),
        a_max=limits.a_max,
        period=limits.period,
        n_links=solver.n_links,
        staggered=staggered_cables(limits),
    )
    if problems:
        raise InputError(problems)
    request = head_sequence(
        start=first, stop=last, speed=speed, period=limits.period, path_length=solver.path_length
    )
    return rscp(solver, request, limits=limits, method=method, k_max=k_max)


def rscp(
    solver: SlidingControlPoints,
    sequence: HeadSequence,
    *,
    limits: MotionLimits,
    method: Method = "optimal",
    k_max: int = 10,
) -> Trajectory:
    """Algorithm 1: time-scale a head sliding sequence into a motion that holds the limits.

    The sequence gives the motion request: its first and last lengths and its
    commanded head speed (the head never slides faster, unless
    ``limits.head_speed`` says otherwise).

    Returns:
        The :class:`~scdm.motion.trajectory.Trajectory`, starting at rest at the
        sequence's first length and ending at rest exactly at its last; its
        ``issues`` list every limit it breaks (none of the time-scaling
        kind for ``optimal`` unless k_max ran out).
    """
    if method not in ("optimal", "paper"):
        raise InputError(Problem("method", f"must be 'optimal' or 'paper', got {method!r}"))
    if not (isinstance(k_max, int) and k_max >= 1):
        raise InputError(Problem("k_max", f"must be a positive integer, got {k_max!r}"))
    if sequence.period != limits.period:
        limits = dataclasses.replace(limits, period=sequence.period)
    if limits.head_speed is None:
        limits = dataclasses.replace(limits, head_speed=sequence.speed)
    start, stop = sequence.start, sequence.stop
    if start == stop:
        return evaluate(solver, np.array([start]), limits=limits, method=method)
    if abs(stop - start) <= TINY_MOTION * solver.link_length:
        return evaluate(solver, np.array([start, stop]), limits=limits, method=method)
    model = PathModel(solver, start=start, stop=stop, limits=limits)
    if method == "optimal":
        heads, answer = optimal_heads(model, k_max=k_max)
    else:
        heads, answer = paper_heads(model, sequence, k_max=k_max)
    return evaluate(solver, heads, limits=limits, method=method, answer=answer)


def _solver_and_limits(
    scene: Scene | SlidingControlPoints, limits: MotionLimits | None
) -> tuple[SlidingControlPoints, MotionLimits]:
    if isinstance(scene, SlidingControlPoints):
        if limits is None:
            raise InputError(Problem("limits", "are required when planning from a bare solver"))
        return scene, limits
    solver = SlidingControlPoints.from_scene(scene)
    return solver, MotionLimits.from_scene(scene) if limits is None else limits


__all__ = ["Method", "plan", "rscp"]
