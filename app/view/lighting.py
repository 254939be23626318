"""How the scene is lit: viser's full lighting, or a plain one for software rendering.

A browser without a GPU (a remote desktop, a virtual machine, a headless test
browser) renders WebGL on the CPU. There, prefiltering viser's environment map
costs seconds of CPU for every page opened, and the default lights' shadow
maps a share of every frame drawn after (``python -m benchmarks.bench_browser``
measures both, in headless Chromium on the demo).
``"plain"`` lights the scene with viser's default lights alone, without
shadows: colours and shapes are the same, the shading is flatter.
"""

from __future__ import annotations

from typing import Literal

import viser

Lighting = Literal["full", "plain"]
LIGHTINGS: tuple[Lighting, ...] = ("full", "plain")


def configure_lighting(server: viser.ViserServer, lighting: Lighting) -> None:
    """Light ``server``'s scene for every browser: ``"full"`` is viser's own default."""
    if lighting not in LIGHTINGS:
        raise ValueError(f"lighting must be one of {', '.join(LIGHTINGS)}, got {lighting!r}")
    if lighting == "plain":
        server.scene.configure_environment_map(None)
        server.scene.configure_default_lights(True, cast_shadow=False)


__all__ = ["LIGHTINGS", "Lighting", "configure_lighting"]
