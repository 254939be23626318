"""Error types that say what is wrong and where.

Every user-facing failure in scdm is one of these: a :class:`Problem` names the
location (a scene field such as ``path[3][1]`` or a control point index) and
what is wrong with it, and a :class:`ScdmError` carries one or more problems.
Command-line tools print the problems and exit with status 2 instead of
showing a traceback.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Problem:
    """One thing wrong with an input.

    Attributes:
        location: Where the problem is, e.g. ``"robot.link_length"`` or
            ``"path[4]"``. Empty when it concerns the input as a whole.
        message: What is wrong, in words a user can act on.
    """

    location: str
    message: str

    def __str__(self) -> str:
        return f"{self.location}: {self.message}" if self.location else self.message


class ScdmError(ValueError):
    """An input that scdm cannot use, with every problem found in it."""

    def __init__(self, problems: list[Problem] | Problem | str) -> None:
        if isinstance(problems, str):
            problems = [Problem("", problems)]
        elif isinstance(problems, Problem):
            problems = [problems]
        self.problems: list[Problem] = list(problems)
        super().__init__("; ".join(str(p) for p in self.problems))


class SceneError(ScdmError):
    """A scene file or scene value that is malformed or inconsistent."""


class SolverError(ScdmError):
    """A request the solver cannot answer (the message names the culprit)."""
