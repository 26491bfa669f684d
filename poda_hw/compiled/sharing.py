"""What `copy.deepcopy` of a solver or a kernel table shares: the engine is copied before every live
command (the live frame source's snapshot, to roll a refused command back), so its solvers' copies must
be cheap. A solver's tables are set when it is made and only read after; its workspaces and default
outputs are scratch that a copy needs of its own, so that the two may compute side by side."""

from __future__ import annotations

import copy
import types
from typing import Any


class SharesTables:
    """Mixin: a deep copy is a shallow one whose attributes named in `_scratch` are deep-copied (every
    other attribute — read-only tables, the chain or figure — is shared)."""

    _scratch: tuple[str, ...] = ()

    def __deepcopy__(self, memo: dict) -> Any:
        new = copy.copy(self)
        memo[id(self)] = new
        for name in self._scratch:
            setattr(new, name, copy.deepcopy(getattr(self, name), memo))
        return new


class Kernels(types.SimpleNamespace):
    """A back end's kernels by name (functions or numba dispatchers) and its `name`: copies share it."""

    def __copy__(self) -> Kernels:
        return self

    def __deepcopy__(self, memo: dict) -> Kernels:
        return self
