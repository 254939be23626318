"""``scdm-app --lighting``: what a new browser is told about the scene's lights."""

from __future__ import annotations

import pytest
import viser
from viser import _messages

from scdm_app._main import build_parser
from scdm_app.view.lighting import configure_lighting


def _lighting_messages(server: viser.ViserServer) -> list[object]:
    """The lighting messages a browser connecting now would receive, oldest first."""
    buffer = server._websock_server.get_message_buffer()
    kinds = (_messages.EnableLightsMessage, _messages.EnvironmentMapMessage)
    return [m for m in buffer.message_from_id.values() if isinstance(m, kinds)]


@pytest.fixture
def server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


def test_plain_lighting_has_no_environment_map_and_no_shadows(server) -> None:
    configure_lighting(server, "plain")
    messages = _lighting_messages(server)
    lights = [m for m in messages if isinstance(m, _messages.EnableLightsMessage)]
    maps = [m for m in messages if isinstance(m, _messages.EnvironmentMapMessage)]
    assert lights and lights[-1].enabled and not lights[-1].cast_shadow
    assert maps and maps[-1].hdri_data is None


def test_full_lighting_leaves_visers_defaults(server) -> None:
    before = _lighting_messages(server)
    configure_lighting(server, "full")
    assert _lighting_messages(server) == before


def test_the_option_is_full_unless_asked_and_refuses_other_names(capsys) -> None:
    assert build_parser().parse_args([]).lighting == "full"
    assert build_parser().parse_args(["--lighting", "plain"]).lighting == "plain"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--lighting", "dim"])
    assert "invalid choice: 'dim'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="lighting must be one of full, plain"):
        configure_lighting(viser.ViserServer.__new__(viser.ViserServer), "dim")  # type: ignore[arg-type]
