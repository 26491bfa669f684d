"""The `record` driver: writes every goal it is sent to an .npz (the bus's `port` is the file path).

The file holds `ticks` (n_frames, n_servos) int64, `ids` (n_servos,) and `torque` (n_frames,) bool
(whether torque was on when the frame was sent); it is written on the first close. A write that fails
(the directory gone, the disk full, a goal of the wrong length) is returned by `close()` as a `port`
fault naming the file, since close never raises (drivers/base.py).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import PodaError
from .base import BusFault
from .null import NullDriver


class RecordDriver(NullDriver):
    """A `null` bus that keeps every goal and writes them on `close()` (see the module docstring)."""

    path: Path | None = None  # set by open(): a bus never opened writes nothing

    def open(self) -> None:
        path = Path(self.bus.port)
        if not path.parent.is_dir():
            raise PodaError(f"bus '{self.bus.name}': cannot record to {path}: no such directory")
        super().open()
        self._ticks: list[np.ndarray] = []
        self._torque: list[bool] = []
        self.path = path

    def write_goal(self, ticks: np.ndarray) -> None:
        super().write_goal(ticks)
        self._ticks.append(self.goal.copy())
        self._torque.append(self.torque_on)

    def close(self) -> list[BusFault]:
        path, self.path = self.path, None  # written once: closing again writes nothing
        faults = self._save(path) if path is not None else []
        return faults + super().close()

    def _save(self, path: Path) -> list[BusFault]:
        """Write the goals to `path`; what stops it is returned as a `port` fault naming the file."""
        n = len(self.bus.servos)
        wrong = [k for k, t in enumerate(self._ticks) if t.shape != (n,)]
        if wrong:
            why = f"goal {wrong[0]} has {self._ticks[wrong[0]].size} ticks for the bus's {n} servos"
        else:
            try:
                np.savez(path, ticks=np.array(self._ticks, dtype=np.int64).reshape(-1, n), ids=self.bus.ids,
                         torque=np.array(self._torque, dtype=bool))
                return []
            except OSError as e:
                why = str(e)
        return [BusFault(self.bus.name, None, "port", None, 0, f"cannot write {path}: {why}")]
