"""MuJoCo, imported once for the physics stage.

MuJoCo's Python bindings are a compiled module without type stubs, so the type
checker cannot see their names; they are typed as ``Any`` here, in one place.

MuJoCo prints its warnings and appends them to ``MUJOCO_LOG.TXT`` in the working
directory. The simulation reads the warning counters instead (a divergence is a
:class:`~scdm.physics.PhysicsFault` with its own message), so the text goes to
Python's logging, not into the user's folder.
"""

from __future__ import annotations

import importlib
import logging
from typing import Any

mujoco: Any = importlib.import_module("mujoco")
_log = logging.getLogger("scdm.physics")
mujoco.set_mju_user_warning(lambda text: _log.warning("MuJoCo: %s", text))

__all__ = ["mujoco"]
