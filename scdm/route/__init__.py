"""Routes: control points planned for the whole body, clear of obstacles, within every limit.

A stage above :mod:`scdm.safety`: :func:`route` plans control points from
path[0] to a goal; :func:`repair` moves a path's control points as little as
it can until the path passes every check (:func:`assess`). May import every
stage below it; never :mod:`scdm.cli`.
"""

from __future__ import annotations

from scdm.route.assess import Assessment, assess
from scdm.route.planner import DEFAULT_MARGIN, NoRouteError, Route, route
from scdm.route.repair_path import Repair, repair

__all__ = [
    "DEFAULT_MARGIN",
    "Assessment",
    "NoRouteError",
    "Repair",
    "Route",
    "assess",
    "repair",
    "route",
]
