"""The Problems tab's rows you can go to: each problem, where it is, and a way there.

viser's markdown is not clickable, so the rows are also the options of a
dropdown: choosing one sets the head slider where the problem is worst,
selects its control point and cages the point and the obstacle in 3D
(:class:`~scdm_app.view.highlight.Highlight`); "Go there" does it again for the
row shown. Every row names what it is about: the obstacle (by its name and
index in the scene), the control point and the head-length span.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import viser

from ..compute.problems import Analysis, ObstacleProblem, PointProblem

NO_ROW: str = "(choose a problem to go there)"
MAX_ROWS = 60
KIND_WORDS = {
    "control_angle": "control angle",
    "planning_angle": "planning angle",
    "joint_angle": "joint angle",
    "off_control_line": "no exact configuration",
}


@dataclasses.dataclass(frozen=True)
class Row:
    """One problem to go to.

    Attributes:
        label: the dropdown option (plain text; unique).
        head: the head length to show it at (mm).
        point: the control point it is about.
        obstacle: the obstacle it is about, if any.
    """

    label: str
    head: float
    point: int
    obstacle: int | None


def problem_rows(analysis: Analysis) -> tuple[Row, ...]:
    """The rows of an analysis: obstacles met first (in order of contact), then limits."""
    rows = [_obstacle_row(p) for p in analysis.obstacle_problems]
    rows += [_limit_row(p) for p in analysis.problems]
    out, seen = [], set()
    for i, row in enumerate(rows[:MAX_ROWS]):
        label = f"{i + 1}. {row.label}"
        if label not in seen:
            seen.add(label)
            out.append(dataclasses.replace(row, label=label))
    return tuple(out)


def _span(first: float, last: float) -> str:
    if math.isclose(first, last, abs_tol=0.5):
        return f"{first:.0f} mm"
    return f"{first:.0f}-{last:.0f} mm"


def _obstacle_row(p: ObstacleProblem) -> Row:
    links = f"link {p.links[0]}" if len(p.links) == 1 else f"links {p.links[0]}-{p.links[-1]}"
    name = p.name if p.name == f"obstacle[{p.obstacle}]" else f"{p.name} (obstacle[{p.obstacle}])"
    label = (
        f"{name[:60]}: meets {links} near point {p.point}, head {_span(p.first_head, p.last_head)}"
        f" (deepest {p.depth:.0f} mm at {p.worst_head:.0f} mm)"
    )
    return Row(label, p.worst_head, p.point, p.obstacle)


def _limit_row(p: PointProblem) -> Row:
    kind = KIND_WORDS.get(p.kind, p.kind)
    where = f", {p.where}" if p.where else ""
    base = " leaving the base" if p.at_base else ""
    worst = f" {p.worst_text}" if p.worst_text else ""
    head = p.worst_head if math.isfinite(p.worst_head) else p.first_head
    label = f"point {p.index}: {kind}{worst}{where}{base}, head {_span(p.first_head, p.last_head)}"
    return Row(label, head, p.index, None)


class ProblemList:
    """The dropdown of problems and its "Go there" button (build it in the Problems tab).

    Args:
        gui: the server's GUI API.
        go: shows a problem: ``go(head=..., point=..., obstacle=..., client=...)``.
        guarded: wraps a callback so that it never raises.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        *,
        go: Callable[..., None],
        guarded: Callable[[Callable[[Any], None]], Callable[[Any], None]],
    ) -> None:
        self._go = go
        self.rows: tuple[Row, ...] = ()
        initial: tuple[str, ...] = (NO_ROW,)
        self.choice: viser.GuiDropdownHandle[str] = gui.add_dropdown(
            "Go to problem",
            initial,
            initial_value=NO_ROW,
            hint="Sets the head slider there, selects the control point and highlights it",
        )
        self.again = gui.add_button("Go there", icon=viser.Icon.FOCUS_2, disabled=True)
        self.choice.on_update(guarded(self._chosen))
        self.again.on_click(guarded(self._chosen))

    def _chosen(self, event: Any) -> None:
        self.go_to(str(self.choice.value), client=getattr(event, "client", None))

    def show(self, analysis: Analysis) -> None:
        """List the problems of ``analysis`` (the worker writes this; no callback fires)."""
        self.rows = problem_rows(analysis)
        options = (NO_ROW,) + tuple(r.label for r in self.rows)
        if tuple(self.choice.options) != options:
            self.choice.options = options
            self.choice.value = NO_ROW
        self.again.disabled = not self.rows

    def clear(self) -> None:
        """No problems listed (a new scene is being analysed)."""
        self.rows = ()
        self.choice.options = (NO_ROW,)
        self.choice.value = NO_ROW
        self.again.disabled = True

    def go_to(self, label: str, *, client: Any | None = None) -> bool:
        """Show the row labelled ``label`` (a browser's value: only a listed row counts).

        ``client``, the browser that chose it, has its view framed on the problem.
        """
        row = next((r for r in self.rows if r.label == label), None)
        if row is None:
            return False
        self._go(head=row.head, point=row.point, obstacle=row.obstacle, client=client)
        return True


__all__ = ["NO_ROW", "ProblemList", "Row", "problem_rows"]
