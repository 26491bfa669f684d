"""The emulated servo on its own: control tables, register codecs, motion model, watchdog, errors."""

import ast
import dataclasses
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from poda_hw.sim import servo as servo_module
from poda_hw.sim.bus import EmulatedBus
from poda_hw.sim.servo import ACCESS, LENGTH, LIMIT, RANGE, RESULT_FAIL, EmulatedServo, decode, encode
from poda_hw.sim.servo_tables import MODELS, RPM, Register, model_by_number


def test_tables_are_consistent():
    for m in MODELS.values():
        regs = sorted(m.registers, key=lambda r: r.addr)
        for a, b in zip(regs, regs[1:]):
            assert a.addr + a.size <= b.addr, f"{m.name}: {a.name} overlaps {b.name}"
        assert m.reg("model_number").default == m.model_number
        assert model_by_number(m.protocol, m.model_number) is m
        for name in ("id", "return_delay", "status_return_level", "torque_enable", "goal_position",
                     "present_position", "present_velocity", "present_load", "min_position_limit",
                     "max_position_limit", "present_temperature"):
            assert m.has(name), (m.name, name)


def test_table_facts_from_the_manuals():
    xl = MODELS["XL430-W250"]
    assert (xl.model_number, xl.reg("goal_position").addr, xl.reg("present_position").addr) == (1060, 116, 132)
    assert xl.reg("torque_enable").addr == 64 and not xl.reg("torque_enable").eeprom
    assert xl.reg("max_position_limit").eeprom and xl.reg("bus_watchdog").addr == 98
    assert xl.ticks_per_turn == 4096 and xl.max_speed_rad_s == pytest.approx(57 * RPM)
    assert MODELS["XM430-W350"].reg("present_load").name == "present_current"
    ax = MODELS["AX-12A"]
    assert (ax.reg("goal_position").addr, ax.reg("present_position").addr, ax.reg("torque_enable").addr) == (30, 36, 24)
    assert ax.range_rad == pytest.approx(math.radians(300))
    sts = MODELS["STS3215"]
    assert (sts.model_number, sts.reg("goal_position").addr, sts.reg("present_position").addr) == (777, 42, 56)
    assert sts.endian == "little" and MODELS["SCS0009"].endian == "big"
    assert sts.reg("present_position").sign_bit == 15


@given(st.integers(-32767, 32767))
def test_sign_magnitude_round_trip(v):
    reg = Register("x", 0, 2, sign_bit=15)
    for endian in ("little", "big"):
        assert decode(reg, encode(reg, v, endian), endian) == v
    if v < 0:
        assert encode(reg, v, "little") == ((-v) | 0x8000).to_bytes(2, "little")


@given(st.integers(-(2**31), 2**31 - 1))
def test_twos_complement_round_trip(v):
    reg = Register("x", 0, 4, signed=True)
    assert decode(reg, encode(reg, v, "little"), "little") == v


def bus_of(model="XL430-W250", **kw):
    bus = EmulatedBus(MODELS[model].protocol, {1: model}, **kw)
    bus.step(0.0)  # lock-step from here
    return bus, bus.servo(1)


def test_power_on_goal_equals_present_and_torque_off():
    _, s = bus_of()
    assert s.present_ticks == s.goal_ticks == 2048 and not s.torque_enabled


def test_motion_is_velocity_limited_by_the_model_speed():
    bus, s = bus_of()
    s.bus_write(64, b"\x01")
    s.bus_write(116, (4000).to_bytes(4, "little"))
    vmax = MODELS["XL430-W250"].max_speed_ticks_s
    dt = 0.01
    last = s.present_ticks
    steps = 0
    while s.present_ticks != 4000:
        bus.step(dt)
        assert abs(s.present_ticks - last) <= vmax * dt + 1
        last = s.present_ticks
        steps += 1
    assert steps * dt == pytest.approx((4000 - 2048) / vmax, abs=2 * dt)
    assert s.read(122, 1) == 0  # not moving any more


def test_profile_velocity_and_acceleration_limit_motion():
    bus, s = bus_of()
    m = MODELS["XL430-W250"]
    s.bus_write(108, (20).to_bytes(4, "little"))  # profile acceleration: 20 × 214.577 rev/min²
    s.bus_write(112, (100).to_bytes(4, "little"))  # profile velocity: 100 × 0.229 rev/min
    s.bus_write(64, b"\x01")
    s.bus_write(116, (3500).to_bytes(4, "little"))
    vmax = 100 * m.velocity_unit_rad_s / m.rad_per_tick
    amax = 20 * m.accel_unit_rad_s2 / m.rad_per_tick
    dt, v_prev = 0.005, 0.0
    for _ in range(2000):
        bus.step(dt)
        v = s.present_velocity_ticks_s
        assert abs(v) <= vmax + 1e-6
        assert abs(v - v_prev) <= amax * dt + 1e-6
        v_prev = v
        if s.present_ticks == 3500 and v == 0:
            break
    assert s.present_ticks == 3500
    present_velocity = s.read(128, 4)
    assert present_velocity == 0


def test_instant_mode_jumps_to_goal():
    bus, s = bus_of(instant=True)
    s.bus_write(64, b"\x01")
    s.bus_write(116, (100).to_bytes(4, "little"))
    bus.step(1e-6)
    assert s.present_ticks == 100


def test_torque_off_holds_no_position():
    bus, s = bus_of(instant=True)
    s.bus_write(116, (100).to_bytes(4, "little"))
    bus.step(1.0)
    assert s.present_ticks == 2048


def test_eeprom_rule_protocol2():
    _, s = bus_of()
    assert s.bus_write(48, (3000).to_bytes(4, "little")) is None  # torque off: EEPROM writable
    s.bus_write(64, b"\x01")
    assert s.bus_write(48, (3500).to_bytes(4, "little")) == ACCESS
    assert s.read(48, 4) == 3000
    assert s.bus_write(116, (3100).to_bytes(4, "little")) == LIMIT  # beyond the max position limit
    assert s.bus_write(116, b"\x00\x01") == LENGTH  # half a register
    assert s.bus_write(132, (5).to_bytes(4, "little")) == ACCESS  # read-only


def test_eeprom_rule_absent_on_ax_and_feetech():
    _, ax = bus_of("AX-12A")
    ax.bus_write(24, b"\x01")
    assert ax.bus_write(8, (1000).to_bytes(2, "little")) is None
    ax.bus_write(47, b"\x01")  # lock
    assert ax.bus_write(8, (900).to_bytes(2, "little")) == RANGE
    _, sts = bus_of("STS3215")
    sts.bus_write(40, b"\x01")
    assert sts.bus_write(11, (3000).to_bytes(2, "little")) is None
    assert sts.bus_write(42, (4000).to_bytes(2, "little")) is None  # clamped, not refused
    assert sts.goal_ticks == 3000


def test_firmware_rules_are_table_data():
    """An XL430 given Feetech's rules in its table behaves like a Feetech: the rule is the row, not the vendor."""
    xl = MODELS["XL430-W250"]
    like_feetech = dataclasses.replace(xl, eeprom_torque_lock=False, clamps_goal=True)
    s = EmulatedServo(like_feetech, 1, now=lambda: 0.0)
    s.bus_write(64, b"\x01")
    assert s.bus_write(48, (3000).to_bytes(4, "little")) is None     # EEPROM with torque on
    assert s.bus_write(116, (3500).to_bytes(4, "little")) is None    # beyond the limit: clamped
    assert s.goal_ticks == 3000
    for model, goal_error in ((xl, LIMIT), (dataclasses.replace(xl, zero_limits_wheel=True), None)):
        s = EmulatedServo(model, 1, now=lambda: 0.0)
        s.bus_write(48, bytes(4))                                       # both limits 0: wheel mode
        s.bus_write(52, bytes(4))                                       # where the row says so
        assert s.bus_write(116, (100).to_bytes(4, "little")) == goal_error


def test_the_emulated_servo_never_asks_the_protocol():
    tree = ast.parse(Path(servo_module.__file__).read_text())
    asks = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Attribute) and n.attr == "protocol"]
    assert not asks, f"sim/servo.py reads .protocol at lines {asks}"


def test_hardware_error_shutdown_and_reboot():
    bus, s = bus_of()
    s.bus_write(64, b"\x01")
    s.raise_hardware_error(0x20)  # overload
    assert not s.torque_enabled and s.read(70, 1) == 0x20 and s.status_alarm() == 0x20
    assert s.bus_write(64, b"\x01") == RESULT_FAIL
    s.reboot()
    assert s.read(70, 1) == 0 and s.bus_write(64, b"\x01") is None


def test_reboot_restores_ram_keeps_eeprom_and_position():
    bus, s = bus_of(instant=True)
    s.bus_write(48, (3000).to_bytes(4, "little"))
    s.bus_write(64, b"\x01")
    s.bus_write(116, (2500).to_bytes(4, "little"))
    bus.step(0.1)
    s.reboot()
    assert s.read(48, 4) == 3000 and not s.torque_enabled
    assert s.present_ticks == 2500 == s.goal_ticks


def test_bus_watchdog_stops_the_servo():
    bus, s = bus_of()
    s.bus_write(98, bytes([5]))  # 100 ms
    s.bus_write(64, b"\x01")
    s.bus_write(116, (4000).to_bytes(4, "little"))
    bus.step(0.05)
    s.heard()
    bus.step(0.09)
    assert s.read(98, 1) == 5  # heard within the interval
    bus.step(0.02)
    assert s.read(98, 1) == 0xFF  # 110 ms of silence: tripped
    stopped = s.present_ticks
    assert 2048 < stopped < 4000 and s.goal_ticks == stopped
    bus.step(0.5)
    assert s.present_ticks == stopped
    assert s.bus_write(116, (4000).to_bytes(4, "little")) == RANGE
    assert s.bus_write(98, b"\x00") is None
    assert s.bus_write(116, (4000).to_bytes(4, "little")) is None


def test_watchdog_idle_with_torque_off():
    bus, s = bus_of()
    s.bus_write(98, bytes([1]))
    bus.step(1.0)
    assert s.read(98, 1) == 1


def test_external_model_drives_present_and_reads_goal():
    bus, s = bus_of()
    s.external = True
    s.bus_write(64, b"\x01")
    s.bus_write(116, (3000).to_bytes(4, "little"))
    bus.step(1.0)
    assert s.present_ticks == 2048  # the motion model is off
    s.set_present(2100, velocity_ticks_s=50.0, load=-30)
    assert s.present_ticks == 2100 and s.goal_ticks == 3000 and s.torque_enabled
    assert decode(MODELS["XL430-W250"].reg("present_load"), s.mem[126:128], "little") == -30


def test_host_write_of_present_position_poses_the_horn():
    bus, s = bus_of("STS3215")
    s.write(56, 2, 1500)
    bus.step(0.1)
    assert s.present_ticks == 1500


def test_homing_offset_shifts_present():
    bus, s = bus_of()
    s.bus_write(20, (100).to_bytes(4, "little", signed=True))
    bus.step(0.01)
    assert s.present_ticks == 2148
    _, f = bus_of("STS3215")
    f.bus_write(31, (100).to_bytes(2, "little"))  # Feetech: present = physical - offset
    assert f.present_ticks == 1948


def test_factory_reset_keeps_id_on_option_1():
    _, s = bus_of()
    s.bus_write(7, b"\x05")
    s.bus_write(9, b"\x00")
    assert s.bus_factory_reset(0x01) is None
    assert s.id == 5 and s.read(9, 1) == 250
    assert s.bus_factory_reset(0xFF) is None and s.id == 1


# -- the closed-form motion (servo.advance) -----------------------------------------------------------

from poda_hw.sim.servo import advance  # noqa: E402


def _substeps(x, v, target, vmax, amax, dt, h=1e-5):
    """The same approach rule integrated in small steps (the emulator's former 1 ms substep model)."""
    while dt > 1e-12 and not (x == target and v == 0.0):
        step_h = min(dt, h)
        dt -= step_h
        err = target - x
        v_des = math.copysign(min(vmax, math.sqrt(2.0 * amax * abs(err))), err)
        v_new = v + max(-amax * step_h, min(amax * step_h, v_des - v))
        step = 0.5 * (v + v_new) * step_h
        if abs(err) <= abs(step) + 1e-9 and abs(v_new) <= amax * step_h + 1e-9:
            return float(target), 0.0
        x, v = x + step, v_new
    return x, v


motion = dict(x=st.floats(0, 4095), v=st.floats(-400, 400), target=st.integers(0, 4095),
              vmax=st.floats(50, 800), amax=st.floats(500, 20000), dt=st.floats(0.0, 0.3))


@settings(deadline=None)
@given(**motion)
def test_advance_is_a_flow_splitting_the_interval_changes_nothing(x, v, target, vmax, amax, dt):
    whole = advance(x, v, target, vmax, amax, dt)
    half = advance(*advance(x, v, target, vmax, amax, dt / 2), target, vmax, amax, dt / 2)
    assert half[0] == pytest.approx(whole[0], abs=1e-6)
    assert half[1] == pytest.approx(whole[1], abs=1e-5)


@settings(deadline=None, max_examples=60)
@given(**motion)
def test_advance_respects_the_limits_and_matches_small_steps(x, v, target, vmax, amax, dt):
    x1, v1 = advance(x, v, target, vmax, amax, dt)
    assert abs(v1 - v) <= amax * dt + 1e-6
    assert abs(v1) <= max(abs(v), vmax) + 1e-6
    xs, vs = _substeps(x, v, target, vmax, amax, dt)
    assert x1 == pytest.approx(xs, abs=0.05 + 1e-4 * abs(v))
    if abs(xs - target) > 0.05:  # (at the target the stepped rule chatters around it)
        assert v1 == pytest.approx(vs, abs=amax * 4e-5 + 1e-6)


@pytest.mark.parametrize("distance", [30.0, 3000.0])
def test_advance_arrives_at_rest_in_the_minimum_time(distance):
    vmax, amax = 400.0, 2000.0
    # from rest: a triangle (never reaching vmax) for short moves, a trapezoid for long ones
    t = (distance / vmax + vmax / amax if distance >= vmax ** 2 / amax else 2 * math.sqrt(distance / amax))
    assert advance(0.0, 0.0, distance, vmax, amax, t * 0.999)[0] < distance
    assert advance(0.0, 0.0, distance, vmax, amax, t * 1.001) == (distance, 0.0)
    assert advance(0.0, 0.0, distance, vmax, amax, t / 2)[0] == pytest.approx(distance / 2)


def test_advance_too_fast_to_stop_brakes_through_the_target_and_comes_back():
    x, v = advance(0.0, 500.0, 10.0, 500.0, 1000.0, 0.4)
    assert x > 10.0 and v < 500.0 - 1000.0 * 0.4 + 1e-9  # braking at amax the whole time, past the target
    assert advance(0.0, 500.0, 10.0, 500.0, 1000.0, 5.0) == (10.0, 0.0)


def test_advance_without_an_acceleration_limit_moves_at_the_speed_cap():
    assert advance(0.0, 0.0, 100.0, 200.0, math.inf, 0.25) == (50.0, 200.0)
    assert advance(0.0, 0.0, 100.0, 200.0, math.inf, 1.0) == (100.0, 0.0)
