"""Display units: scdm works in millimetres, the 3D view in metres."""

from __future__ import annotations

MM = 1e-3
"""Metres per millimetre: scene units to display units."""

__all__ = ["MM"]
