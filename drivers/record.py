"""The `record` driver: writes every goal it is sent to an .npz (the bus's `port` is the file path).

The file holds `ticks` (n_frames, n_servos) int64, `ids` (n_servos,) and `torque` (n_frames,) bool
(whether torque was on when the frame was sent); it is written on close. A write that fails (the
directory gone, the disk full) is returned by `close()` as a `port` fault naming the file, since close
never raises (drivers/base.py).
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
        faults: list[BusFault] = []
        if self.path is not None:
            ticks = np.array(self._ticks, dtype=np.int64).reshape(-1, len(self.bus.servos))
            try:
                np.savez(self.path, ticks=ticks, ids=self.bus.ids, torque=np.array(self._torque, dtype=bool))
            except OSError as e:
                faults.append(BusFault(self.bus.name, None, "port", None, 0, f"cannot write {self.path}: {e}"))
        return faults + super().close()
