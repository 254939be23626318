"""The controller panel's line-use status: the serial line's budget at the chosen baud rate."""

from __future__ import annotations

from scdm import Scene
from scdm.hardware.wire import wire_budget
from scdm.scene import app_scene_path
from scdm_app._markup import shown_text
from tests._helpers import serve, wait_for


def _use(baud: int) -> str:
    """The worst period's line use the protocol's own frame sizes give (as the panel says it)."""
    budget = wire_budget(n_links=12, baud=baud, period=0.02, telemetry_every=5)
    return f"{100 * budget.worst_use:.0f} %"


def test_panel_shows_the_line_use_for_the_chosen_baud() -> None:
    with serve(Scene.load(app_scene_path()), origin_checked=False) as app:
        device = app.device
        assert not device.wire.visible  # controller off: nothing about a line
        device.mode.value = "serial"
        device._mode_changed(None)
        assert wait_for(lambda: "fits" in device.wire.content, timeout=10.0)
        assert device.wire.visible
        fast, slow = _use(460800), _use(115200)
        assert "460800 baud, 12 links" in device.wire.content and fast in device.wire.content
        device.baud.value = "115200"  # the dropdown of standard rates
        assert wait_for(lambda: "too slow" in device.wire.content, timeout=10.0)
        text = shown_text(device.wire.content)  # as the browser shows the escaped markdown
        assert slow in text and f"460800 baud ({fast})" in text and "..." not in text
        device.mode.value = "simulated"
        device._mode_changed(None)
        assert wait_for(lambda: not device.wire.visible, timeout=10.0)
