"""Editing a TOML document in place with tomlkit, its comments and layout kept (`poda tune`'s gait
tables, the studio's edits).

    tail = trailing(table)          # the comments and blank lines ending `table` (they lead into the
    table["new_key"] = 1.0          # next table), taken off, a key added,
    table.value.body.extend(tail)   # and put back after it
"""

from __future__ import annotations

from typing import Any


def trailing(table: Any) -> list:
    """Remove and return the comments and blank lines at the end of a tomlkit table's body."""
    body = table.value.body
    tail: list = []
    while body and body[-1][0] is None:
        tail.insert(0, body.pop())
    return tail
