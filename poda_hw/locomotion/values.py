"""Values the walk makes and never changes, shared by the engine's copies.

Every live command starts with `copy.deepcopy(engine)` (the trial that walks the change through), and
the live frame source takes one before each command. The legs' cycles, their states and logged
changes, the transfers in flight and the block computed ahead are frozen dataclasses whose arrays are
read-only: a copy of one is the value itself (`Immutable`), so such a copy rebuilds none of them.
(Not in `poda_hw.compiled`: an edit there moves the kernels' cache, `compiled.backend.KEYED_SOURCES`.)
"""

from __future__ import annotations

from typing import Any


class Immutable:
    """Mixin for a value never changed once made (a frozen dataclass whose arrays are read-only): a copy,
    deep or not, is the value itself."""

    __slots__ = ()

    def __copy__(self) -> Any:
        return self

    def __deepcopy__(self, memo: dict) -> Any:
        return self
