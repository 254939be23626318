"""Setting a GUI handle's props only when they change.

viser casts and compares every prop assignment against the props' type hints
before it drops an unchanged one: about 30 us each, and a drag frame assigned
some 20 unchanged GUI props (buttons' ``disabled``, labels, icons, texts).
"""

from __future__ import annotations

from typing import Any


def assign(handle: Any, **props: Any) -> None:
    """Set each of ``props`` on ``handle`` whose value differs from the handle's.

    For plain values (bool, number, str, enum); an array's ``!=`` is no truth value.
    """
    for name, value in props.items():
        if getattr(handle, name) != value:
            setattr(handle, name, value)
