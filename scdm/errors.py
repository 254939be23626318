"""Error types that say what is wrong and where: one tree with a single root.

Every failure scdm reports is a :class:`ScdmError`; each carries one or more
:class:`Problem` values, each naming its location and what is wrong there::

    ScdmError(Exception)                    anything scdm reports
    +-- InputError(ScdmError, ValueError)   an input scdm cannot use
    |   +-- SceneError                      a malformed or inconsistent scene
    |   +-- SolverError                     a request the solver cannot answer
    +-- ControllerError                     a request a controller refuses at run time
    |                                       (scdm.hardware.errors)
    +-- ControllerFault                     the hardware or its link failed
    |                                       (scdm.hardware.errors)
    +-- ProtocolError                       a frame that breaks the device protocol
                                            (scdm.hardware.protocol)

Command-line tools print the problems and exit with status 2 instead of
showing a traceback. This module imports nothing of scdm.
"""

from __future__ import annotations

import dataclasses

FieldPath = tuple[str | int, ...]
"""Where in an input a value sits: keys and list indices, e.g. ``("path", 3, 1)``."""


def render_field(field: FieldPath) -> str:
    """The field path as written in messages: ``("path", 3, 1)`` -> ``path[3][1]``."""
    out = ""
    for part in field:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else part
    return out


@dataclasses.dataclass(frozen=True, init=False)
class Problem:
    """One thing wrong with an input, and where.

    Attributes:
        field: the input field concerned, as keys and indices (e.g.
            ``("robot", "link_length")`` or ``("path", 4)``); a label such as
            ``"--head"`` or ``"controller"`` is a field of one name. Empty
            when the problem concerns the input as a whole.
        message: what is wrong, in words a user can act on.
        control_point: the path control point concerned, when there is one.
        joint: the joint concerned (0 is the tail), when there is one.
    """

    field: FieldPath
    message: str
    control_point: int | None
    joint: int | None

    def __init__(
        self,
        field: FieldPath | str,
        message: str,
        *,
        control_point: int | None = None,
        joint: int | None = None,
    ) -> None:
        if isinstance(field, str):
            field = (field,) if field else ()
        if control_point is None and len(field) >= 2 and field[0] == "path":
            index = field[1]
            control_point = index if isinstance(index, int) else None
        object.__setattr__(self, "field", tuple(field))
        object.__setattr__(self, "message", message)
        object.__setattr__(self, "control_point", control_point)
        object.__setattr__(self, "joint", joint)

    @property
    def location(self) -> str:
        """The field as written in messages, e.g. ``path[3][1]``; empty for the whole input."""
        return render_field(self.field)

    def __str__(self) -> str:
        where = self.location
        return f"{where}: {self.message}" if where else self.message


class ScdmError(Exception):
    """The root of every error scdm raises, with every problem found."""

    def __init__(self, problems: list[Problem] | Problem | str) -> None:
        if isinstance(problems, str):
            problems = [Problem("", problems)]
        elif isinstance(problems, Problem):
            problems = [problems]
        self.problems: list[Problem] = list(problems)
        super().__init__("; ".join(str(p) for p in self.problems))


class InputError(ScdmError, ValueError):
    """An input that scdm cannot use (a value, a file, a command-line argument)."""


class SceneError(InputError):
    """A scene file or scene value that is malformed or inconsistent."""


class SolverError(InputError):
    """A request the solver cannot answer (the message names the culprit)."""


__all__ = [
    "FieldPath",
    "InputError",
    "Problem",
    "ScdmError",
    "SceneError",
    "SolverError",
    "render_field",
]
