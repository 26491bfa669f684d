"""Dynamixel and Feetech drivers (unmodified vendor SDKs) against the emulated servo bus."""

from __future__ import annotations

import time

import numpy as np
import pytest

from poda_hw.bridge.rig import load_rig
from poda_hw.drivers.base import BusFault, BusSpec, ServoSpec
from poda_hw.drivers.dynamixel import DynamixelDriver
from poda_hw.drivers.feetech import FeetechDriver
from poda_hw.drivers.models import MODELS
from poda_hw.errors import PodaError
from poda_hw.sim.bus import EmulatedBus
from tests.conftest import needs

# protocol -> (model, driver class, marker of its SDK's extra) for every protocol the drivers speak; each
# test is marked with the extras it needs, so one SDK missing skips only its own tests
KINDS = {
    "2.0": ("XL430-W250", DynamixelDriver, "dynamixel"),
    "1.0": ("AX-12A", DynamixelDriver, "dynamixel"),
    "sts": ("STS3215", FeetechDriver, "feetech"),
    "scs": ("SCS0009", FeetechDriver, "feetech"),
}


def sdk(protocol: str):
    """The SDK module `protocol`'s driver runs on (the test is marked with its extra)."""
    return needs(KINDS[protocol][2])


def with_sdk(*values):
    """pytest.param(*values) marked with the extra of the protocol among them."""
    (protocol,) = [v for v in values if isinstance(v, str) and v in KINDS]
    return pytest.param(*values, marks=getattr(pytest.mark, KINDS[protocol][2]))


def bus_spec(protocol: str, n: int = 12, watchdog_ms: int = 0, models: dict[int, str] | None = None) -> BusSpec:
    model_name, cls, _ = KINDS[protocol]
    servos = []
    for i in range(1, n + 1):
        m = MODELS[(models or {}).get(i, model_name)]
        servos.append(ServoSpec(i, m, m.centre_ticks - m.ticks // 4, m.centre_ticks + m.ticks // 4, f"j{i}"))
    driver = "dynamixel" if cls is DynamixelDriver else "feetech"
    return BusSpec("main", driver, "emulated", 1_000_000, protocol, tuple(servos), 0, watchdog_ms)


def emulated(protocol: str, n: int = 12, faults: str | None = None, models: dict[int, str] | None = None):
    model_name = KINDS[protocol][0]
    bus = EmulatedBus(protocol, {i: (models or {}).get(i, model_name) for i in range(1, n + 1)},
                      instant=True, faults=faults)
    bus.step(0.0)  # lock-step time: the bus clock moves only when a test says so
    return bus


def driver_on(bus: EmulatedBus, spec: BusSpec):
    cls = KINDS[spec.protocol][1]
    return cls(spec, serial_factory=bus.serial)


@pytest.fixture
def opened():
    """Open drivers are closed after the test even when it fails (Feetech's byte order is global)."""
    made = []

    def make(bus, spec):
        d = driver_on(bus, spec)
        d.open()
        made.append(d)
        return d

    yield make
    for d in made:
        d.close()


# -- driving 12 servos ---------------------------------------------------------------------------------

@pytest.mark.parametrize("rig_name, protocol", [with_sdk("dxl_quadruped", "2.0"), with_sdk("sts_quadruped", "sts")])
def test_drives_twelve_servos_with_one_sync_write_per_frame(rig_name, protocol, opened):
    rig = load_rig(rig_name)
    bus = emulated(protocol)
    d = opened(bus, rig.buses[0])
    infos = d.identify()
    assert [i.id for i in infos] == list(range(1, 13))
    assert {i.model for i in infos} == {KINDS[protocol][0]}
    d.configure()
    d.torque(True)
    assert all(s.torque_enabled for s in bus.servos)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rig.figure.reference_q + rng.uniform(-0.2, 0.2, 12)
        (ticks,) = rig.to_ticks(q)
        before = dict(bus.stats)
        d.write_goal(ticks)
        delta = {k: bus.stats[k] - before.get(k, 0) for k in ("packets", "sync_write", "write")}
        assert delta == {"packets": 1, "sync_write": 1, "write": 0}
        assert [s.goal_ticks for s in bus.servos] == ticks.tolist()
        bus.step(0.02)
        present = d.read_present()
        np.testing.assert_array_equal(present, ticks)
        assert np.all(np.abs(rig.to_radians([present]) - q) <= np.pi / 4096 + 1e-12)
        assert all(s.torque_enabled for s in bus.servos)
    assert d.close() == []
    assert not any(s.torque_enabled for s in bus.servos)


@pytest.mark.parametrize("protocol", [with_sdk("1.0"), with_sdk("scs")])
def test_protocols_without_sync_read_read_servo_by_servo(protocol, opened):
    spec = bus_spec(protocol)
    bus = emulated(protocol)
    d = opened(bus, spec)
    d.identify()
    d.configure()
    d.torque(True)
    ticks = np.arange(12) * 20 + 400
    before = bus.stats["sync_write"]
    d.write_goal(ticks)
    assert bus.stats["sync_write"] == before + 1
    assert [s.goal_ticks for s in bus.servos] == ticks.tolist()
    bus.step(0.02)
    before_reads, before_sync = bus.stats["read"], bus.stats["sync_read"]
    np.testing.assert_array_equal(d.read_present(), ticks)
    assert bus.stats["read"] - before_reads == 12 and bus.stats["sync_read"] == before_sync
    assert d.close() == []
    assert not any(s.torque_enabled for s in bus.servos)


@pytest.mark.parametrize("protocol", [with_sdk("2.0"), with_sdk("sts")])
def test_sync_read_is_one_packet(protocol, opened):
    bus = emulated(protocol)
    d = opened(bus, bus_spec(protocol))
    before = dict(bus.stats)
    d.read_present()
    kind = "fast_sync_read" if protocol == "2.0" else "sync_read"  # X servos: Fast Sync Read (0x8A)
    assert bus.stats[kind] - before.get(kind, 0) == 1
    assert bus.stats["packets"] - before.get("packets", 0) == 1


@pytest.mark.parametrize("protocol", [with_sdk(p) for p in KINDS])
def test_configure_writes_limits_mode_and_return_delay(protocol, opened):
    spec = bus_spec(protocol, n=3, watchdog_ms=100 if protocol == "2.0" else 0)
    bus = emulated(protocol, n=3)
    bus.servo(2).write(*_reg(protocol, "torque_enable"), 1)  # configure must turn torque off first
    d = opened(bus, spec)
    d.configure()
    for s, servo in zip(spec.servos, bus.servos):
        m = s.model
        assert servo.read(*m.min_position_limit) == s.min_ticks
        assert servo.read(*m.max_position_limit) == s.max_ticks
        assert servo.read(*m.return_delay) == 0
        if m.operating_mode:
            assert servo.read(*m.operating_mode) == m.position_mode
        if m.bus_watchdog:
            assert servo.read(*m.bus_watchdog) == 5  # 100 ms in units of 20 ms
        assert not servo.torque_enabled


def _reg(protocol: str, name: str) -> tuple[int, int]:
    return getattr(MODELS[KINDS[protocol][0]], name)


@pytest.mark.dynamixel
def test_watchdog_stops_a_servo_when_the_stream_stops(opened):
    bus = emulated("2.0", n=2)
    d = opened(bus, bus_spec("2.0", n=2, watchdog_ms=100))
    d.configure()
    d.torque(True)
    d.write_goal(np.array([2100, 2100]))
    bus.step(0.25)  # no instruction for 250 ms: the servos stop, and refuse goals until cleared
    d.write_goal(np.array([2200, 2200]))
    assert [s.goal_ticks for s in bus.servos] == [2100, 2100]
    assert d.read_health().watchdog_tripped.tolist() == [True, True]
    d.configure()  # clears the watchdog error
    d.torque(True)
    d.write_goal(np.array([2200, 2200]))
    assert [s.goal_ticks for s in bus.servos] == [2200, 2200]
    assert d.read_health().watchdog_tripped.tolist() == [False, False]


# -- refusing the wrong servo ------------------------------------------------------------------------

@pytest.mark.parametrize("protocol, other", [with_sdk("2.0", "XM430-W350"), with_sdk("sts", None)])
def test_model_mismatch_is_refused_naming_the_id(protocol, other, opened):
    if other is None:  # STS bus: a servo answering with a different model number
        bus = emulated(protocol)
        bus.servo(7).write(3, 2, 778)
        found = "model 778"
    else:
        bus = emulated(protocol, models={7: other})
        found = other
    d = opened(bus, bus_spec(protocol))
    with pytest.raises(PodaError) as e:
        d.identify()
    msg = str(e.value)
    assert "servo 7" in msg and f"expected {KINDS[protocol][0]}" in msg and found in msg
    assert "\n" not in msg


@pytest.mark.dynamixel
def test_a_missing_servo_is_reported_by_id(opened):
    bus = emulated("2.0", n=11)
    d = opened(bus, bus_spec("2.0"))
    with pytest.raises(BusFault) as e:
        d.identify()
    assert e.value.servo_id == 12 and e.value.kind == "timeout"
    assert e.value.code == sdk("2.0").COMM_RX_TIMEOUT


# -- faults give the SDK's own results -----------------------------------------------------------------

def _read_fault(protocol: str, faults: str, opened) -> tuple[EmulatedBus, BusFault]:
    """The BusFault of a present-position read on 4 servos with `faults` injected."""
    bus = emulated(protocol, n=4, faults=faults)
    d = opened(bus, bus_spec(protocol, n=4))
    with pytest.raises(BusFault) as e:
        d.read_present()
    return bus, e.value


@pytest.mark.parametrize("protocol", [with_sdk("2.0"), with_sdk("sts"), with_sdk("1.0")])
def test_dropped_replies_are_timeouts(protocol, opened):
    bus, f = _read_fault(protocol, "drop=1.0", opened)
    assert (f.kind, f.code, f.servo_id) == ("timeout", sdk(protocol).COMM_RX_TIMEOUT, 1)
    assert bus.stats["dropped"] >= 1


@pytest.mark.parametrize("protocol", [with_sdk("2.0"), with_sdk("sts"), with_sdk("scs")])
def test_corrupt_replies_are_corrupt(protocol, opened):
    module = sdk(protocol)
    _, f = _read_fault(protocol, "corrupt=1.0", opened)
    # 2.0 reads by Fast Sync Read: one packet, whose own CRC is the last servo's part's
    assert (f.kind, f.code, f.servo_id) == ("corrupt", module.COMM_RX_CORRUPT, 4 if protocol == "2.0" else 1)
    assert str(module.COMM_RX_CORRUPT) in str(f)


@pytest.mark.parametrize("protocol", [with_sdk("2.0"), with_sdk("sts"), with_sdk("1.0")])
def test_a_silenced_id_is_named(protocol, opened):
    module = sdk(protocol)
    bus = emulated(protocol, n=6, faults="silence=4")
    d = opened(bus, bus_spec(protocol, n=6))
    with pytest.raises(BusFault) as e:
        d.read_present()
    assert (e.value.kind, e.value.code, e.value.servo_id) == ("timeout", module.COMM_RX_TIMEOUT, 4)
    # the servos before and after it still answer on their own
    assert d.scan([3, 4, 5])[0].id == 3 and [i.id for i in d.scan([3, 4, 5])] == [3, 5]


@pytest.mark.parametrize("protocol, status_bit", [with_sdk("2.0", 0x80), with_sdk("sts", 0x20), with_sdk("1.0", 0x20)])
def test_a_hardware_error_shows_in_health_and_refuses_torque(protocol, status_bit, opened):
    bus = emulated(protocol, n=4)
    d = opened(bus, bus_spec(protocol, n=4))
    d.configure()
    d.torque(True)
    bus.servo(3).raise_hardware_error(0x20)  # overload
    h = d.read_health()
    assert h.hardware_error.tolist() == [0, 0, 0x20, 0]
    assert h.status_error[2] & status_bit and not h.status_error[[0, 1, 3]].any()
    assert h.temperature_c.shape == (4,) and np.all(h.temperature_c > 0)
    with pytest.raises(BusFault) as e:
        d.torque(True)
    assert (e.value.kind, e.value.servo_id) == ("error", 3) and e.value.error & status_bit
    assert [s.torque_enabled for s in bus.servos] == [True, True, False, True]


@pytest.mark.parametrize("protocol", [with_sdk("2.0"), with_sdk("sts")])
@pytest.mark.parametrize("transport", ["in-process", "pty"])
def test_a_vanished_port_is_a_port_fault_and_close_still_returns(protocol, transport, opened):
    import dataclasses
    bus = emulated(protocol, n=3)
    spec = bus_spec(protocol, n=3)
    if transport == "pty":
        d = KINDS[protocol][1](dataclasses.replace(spec, port=bus.open_pty()))
        d.open()
    else:
        d = opened(bus, spec)
    try:
        d.torque(True)
        bus.vanish()
        if transport == "pty":
            time.sleep(0.1)  # the pty thread closes the port on its next turn (it polls every 10 ms)
        with pytest.raises(BusFault) as e:
            d.write_goal(np.array([2000, 2000, 2000]))
        assert e.value.kind == "port" and d.bus.port in str(e.value)
        with pytest.raises(BusFault) as e:
            d.read_present()
        assert e.value.kind == "port"
        faults = d.close()  # one port fault per servo: none of them was confirmed off
        assert [(f.kind, f.servo_id) for f in faults] == [("port", s.id) for s in spec.servos]
    finally:
        bus.close()


# -- the pty: the SDKs open /dev/pts/N unmodified -----------------------------------------------------

@pytest.mark.parametrize("rig_name, protocol", [with_sdk("dxl_quadruped", "2.0"), with_sdk("sts_quadruped", "sts")])
def test_over_a_pty(rig_name, protocol):
    import dataclasses
    rig = load_rig(rig_name)
    with EmulatedBus(protocol, {i: KINDS[protocol][0] for i in range(1, 13)}, instant=True) as bus:
        spec = dataclasses.replace(rig.buses[0], port=bus.open_pty())
        d = KINDS[protocol][1](spec)
        d.open()
        try:
            assert len(d.identify()) == 12
            d.configure()
            d.torque(True)
            (ticks,) = rig.to_ticks(rig.figure.reference_q)
            d.write_goal(ticks)
            np.testing.assert_array_equal(d.read_present(), ticks)
            assert bus.stats["sync_write"] == 1
        finally:
            assert d.close() == []
        assert not any(s.torque_enabled for s in bus.servos)


@pytest.mark.dynamixel
@pytest.mark.realtime
def test_over_a_pty_replies_that_come_later_are_waited_for_not_missed():
    # statuses held back 3 ms and spaced by their wire time: the port waits in select() for the
    # missing bytes up to the SDK's packet timeout, so every one of them is read
    import dataclasses
    rig = load_rig("dxl_quadruped")
    with EmulatedBus("2.0", {i: "XL430-W250" for i in range(1, 13)}, instant=True, wire_timing=True,
                     faults="delay_ms=3") as bus:
        d = DynamixelDriver(dataclasses.replace(rig.buses[0], port=bus.open_pty()))
        d.open()
        try:
            d.configure()
            d.torque(True)
            (ticks,) = rig.to_ticks(rig.figure.reference_q)
            for _ in range(3):
                d.write_goal(ticks)
                np.testing.assert_array_equal(d.read_present(), ticks)
            assert d.port.getCurrentTime() == pytest.approx(time.monotonic() * 1e3, abs=50.0)
        finally:
            assert d.close() == []
    assert bus.stats["delayed"] >= 36


@pytest.mark.dynamixel
def test_a_port_that_will_not_open_is_named():
    d = DynamixelDriver(BusSpec("main", "dynamixel", "/dev/no-such-adapter", 1_000_000, "2.0"))
    with pytest.raises(PodaError) as e:
        d.open()
    assert "/dev/no-such-adapter" in str(e.value) and "bus 'main'" in str(e.value)


# -- Feetech byte order is process-global ------------------------------------------------------------

@pytest.mark.feetech
def test_feetech_refuses_sts_and_scs_in_one_process(opened):
    sts = emulated("sts", n=2)
    scs = emulated("scs", n=2)
    first = opened(sts, bus_spec("sts", n=2))
    other = FeetechDriver(BusSpec("legs", "feetech", "emulated", 1_000_000, "scs", bus_spec("scs", n=2).servos),
                          serial_factory=scs.serial)
    with pytest.raises(PodaError) as e:
        other.open()
    assert "process-global" in str(e.value) and "'main'" in str(e.value)
    first.close()
    other.open()  # once the STS bus is closed, SCS may open
    try:
        assert [i.model for i in other.identify()] == ["SCS0009", "SCS0009"]
    finally:
        other.close()


# -- scan ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("protocol", [with_sdk(p) for p in KINDS])
def test_scan_finds_the_servos(protocol):
    bus = emulated(protocol, n=12)
    d = driver_on(bus, BusSpec("scan", "x", "emulated", 1_000_000, protocol))
    d.open()
    try:
        found = d.scan(range(0, 14))
    finally:
        d.close()
    assert [i.id for i in found] == list(range(1, 13))
    assert {(i.model, i.model_number) for i in found} == {(KINDS[protocol][0], MODELS[KINDS[protocol][0]].model_number)}
    from poda_hw.sim.servo_tables import MODELS as SIM
    assert {i.firmware for i in found} == {SIM[KINDS[protocol][0]].firmware}


@pytest.mark.dynamixel
@pytest.mark.feetech
def test_sdk_baud_lists_match_the_drivers():
    candidates = sorted(set(DynamixelDriver.bauds) | set(FeetechDriver.bauds) | {1234, 76800, 4500000})
    for cls, protocol in ((DynamixelDriver, "2.0"), (FeetechDriver, "sts")):
        port = sdk(protocol).PortHandler("unused")
        assert [b for b in candidates if port.getCFlagBaud(b) > 0] == list(cls.bauds)
