"""The ``scdm`` command line: follow, info, check, plan, send and device-sim.

The last stage of the library: may import every other stage.
"""

from __future__ import annotations

from scdm.cli.main import main

__all__ = ["main"]
