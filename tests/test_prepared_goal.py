"""`Driver.prepare_goal`: the SDK builds a coming goal's sync write ahead of its slot (the stream does
it in the slack, drivers/sdkbus.py), and the write then only transmits — the same bytes on the wire as
a write built at the slot, for both SDKs; other ticks than the prepared ones are built as before; the
bus's port is not touched while preparing."""

from __future__ import annotations

import numpy as np
import pytest

from poda_hw.bridge.rig import load_rig
from poda_hw.drivers.registry import load_driver
from poda_hw.sim.bus import EmulatedBus

RIGS = [pytest.param("dxl_quadruped", marks=pytest.mark.dynamixel, id="dynamixel"),
        pytest.param("sts_quadruped", marks=pytest.mark.feetech, id="feetech")]


def on_emulator(rig_name: str):
    rig = load_rig(rig_name)
    b = rig.buses[0]
    bus = EmulatedBus(b.protocol, {s.id: s.model.name for s in b.servos}, instant=True, capture=100)
    drv = load_driver(b.driver)(b, serial_factory=bus.serial)
    drv.open()
    return rig, bus, drv


def sent(bus, n0: int) -> list[bytes]:
    return bus.requests()[n0:]


@pytest.mark.parametrize("rig_name", RIGS)
def test_a_prepared_goal_puts_the_same_bytes_on_the_wire_as_one_built_at_the_slot(rig_name):
    rig, bus, drv = on_emulator(rig_name)
    try:
        a = np.rint(rig.to_ticks(rig.figure.reference_q)[0]).astype(np.int64)
        b = a + np.arange(len(a))
        n0 = len(bus.requests())
        drv.write_goal(b)                   # built at the slot
        built = sent(bus, n0)
        n1 = len(bus.requests())
        drv.prepare_goal(a)
        assert len(bus.requests()) == n1    # preparing sends nothing
        drv.write_goal(a)                   # only transmitted
        drv.prepare_goal(a)
        drv.write_goal(b)                   # other ticks than prepared: built as before
        again = sent(bus, n1)
        assert len(built) == 1 and len(again) == 2 and again[1] == built[0]
        n2 = len(bus.requests())
        drv.write_goal(a)                   # nothing prepared: built at the slot
        assert sent(bus, n2) == [again[0]]
        assert np.array_equal([s.goal_ticks for s in bus.servos], a)
    finally:
        drv.close()
        bus.close()
