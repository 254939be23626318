"""The plotted series of a planned motion, thinned to what a chart can show."""

from __future__ import annotations

import math

import numpy as np

from scdm import (
    Scene,
)

from .motion import Motion

MAX_PLOT_POINTS = 600


def plot_series(motion: Motion, scene: Scene) -> dict[str, np.ndarray]:
    """The plotted series, at most about ``MAX_PLOT_POINTS`` samples.

    Speeds and planning angles keep each bucket's peak (a limit broken
    between two plotted samples still shows); the last sample is kept.
    Keys: ``t`` (s), ``joint_speed`` (max over joints, mm/s), ``head_speed``
    (mm/s), ``v_max``, ``planning`` (max planning angle, degrees),
    ``planning_limit`` (degrees), ``head_x``/``head_y``/``head_z`` (mm).
    """
    total = len(motion.t)
    step = max(1, int(math.ceil(total / MAX_PLOT_POINTS)))
    rows = np.unique(np.append(np.arange(0, total, step), total - 1))
    speeds = np.nan_to_num(motion.joint_speeds(), nan=0.0)
    gamma = np.nan_to_num(np.degrees(motion.planning_angles), nan=0.0)
    peak_speed = np.maximum.reduceat(speeds.max(axis=1), rows)
    head_speed = np.maximum.reduceat(speeds[:, -1], rows)
    peak_gamma = np.maximum.reduceat(gamma.max(axis=1) if gamma.shape[1] else gamma[:, 0], rows)
    head = motion.joints[rows, -1]
    n = len(rows)
    return {
        "t": motion.t[rows],
        "joint_speed": peak_speed,
        "head_speed": head_speed,
        "v_max": np.full(n, scene.limits.v_max),
        "planning": peak_gamma,
        "planning_limit": np.full(n, math.degrees(scene.robot.planning_limit)),
        "head_x": head[:, 0],
        "head_y": head[:, 1],
        "head_z": head[:, 2],
    }


__all__ = ["MAX_PLOT_POINTS", "plot_series"]
