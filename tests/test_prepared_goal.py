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


@pytest.mark.dynamixel
def test_the_stream_prepares_each_goal_before_its_slot_and_the_slot_only_transmits(stream_clock):
    """In a stream every goal written at a slot was prepared before it: `write_goal` finds the SDK's
    packet ready (`_transmit`, not a build; only the start goal before the slots is built), and what
    the servos hold at the end is the last goal."""
    from poda_hw.bridge.stream import Stream, StreamOptions
    from poda_hw.locomotion.engine import Engine
    from tests.conftest import rig_on_emulated_buses
    rig = load_rig("dxl_quadruped")
    frames = list(Engine(rig.figure, gait="walk", period=2.5, rate_hz=50.0).run(0.4))
    (bus,), (drv,) = rig_on_emulated_buses(rig, capture=10_000)
    sent: list[str] = []
    transmit = drv._transmit

    def on_transmit(packet):
        sent.append("prepared")
        return transmit(packet)

    drv._transmit = on_transmit
    with Stream(rig, [drv], StreamOptions(rate_hz=50.0, soft_start_s=0.1, soft_stop_s=0.0)) as s:
        s.open()
        build = drv._sync_write.txPacket
        drv._sync_write.txPacket = lambda: (sent.append("built"), build())[1]
        result = s.run(frames)
    assert result.reason == "end" and result.skipped == 0
    writes = len(frames) + s.ramp_slots  # one per slot; before them, run() holds the present pose
    assert sent.count("prepared") == writes and sent[-writes:] == ["prepared"] * writes, sent
    last = s.arrays()["cmd_ticks"][-1]
    assert np.array_equal([bus.servo(int(i)).goal_ticks for i in s.arrays()["servo_id"]], last)
