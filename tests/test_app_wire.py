"""The controller panel's line-use status: the serial line's budget at the chosen baud rate."""

from __future__ import annotations

from scdm import Scene
from scdm.scene import app_scene_path
from scdm_app._markup import shown_text
from tests._helpers import serve, wait_for


def test_panel_shows_the_line_use_for_the_chosen_baud() -> None:
    with serve(Scene.load(app_scene_path()), origin_checked=False) as app:
        device = app.device
        assert not device.wire.visible  # controller off: nothing about a line
        device.mode.value = "serial"
        device._mode_changed(None)
        assert wait_for(lambda: "fits" in device.wire.content, timeout=10.0)
        assert device.wire.visible
        assert "460800 baud, 12 links" in device.wire.content and "38 %" in device.wire.content
        device.baud.value = "115200"  # the dropdown of standard rates
        assert wait_for(lambda: "too slow" in device.wire.content, timeout=10.0)
        text = shown_text(device.wire.content)  # as the browser shows the escaped markdown
        assert "153 %" in text and "460800 baud (38 %)" in text and "..." not in text
        device.mode.value = "simulated"
        device._mode_changed(None)
        assert wait_for(lambda: not device.wire.visible, timeout=10.0)
