"""The PCA9685 driver (drivers/pca9685.py) against the register-level emulated board (sim/pca9685.py):
the exact register bytes, PRE_SCALE, torque off as full off on every channel (after a run and after a
fault) and goals through the stream equal to the rig's conversion (bad PWM rigs: tests/test_pwm_rigs.py)."""

from __future__ import annotations

import dataclasses
import errno

import numpy as np
import pytest

from poda_hw.bridge.rig import load_rig, resolve_rig
from poda_hw.bridge.stream import EXIT_FAULT, Stream, StreamOptions
from poda_hw.cli import main
from poda_hw.drivers.base import BusFault
from poda_hw.drivers.pca9685 import PCA9685Driver, parse_port, prescale
from poda_hw.errors import PodaError
from poda_hw.locomotion.engine import Engine
from poda_hw.sim.pca9685 import PCA9685, EmulatedSMBus

RATE = 50.0
CHANNELS = list(range(12))


@pytest.fixture(scope="module")
def rig():
    return load_rig("pwm_quadruped")


def board_and_driver(rig, i2c_cls=EmulatedSMBus) -> tuple[PCA9685, PCA9685Driver, EmulatedSMBus]:
    board = PCA9685()
    i2c = i2c_cls({0x40: board})
    return board, PCA9685Driver(rig.buses[0], serial_factory=lambda: i2c), i2c


def led(board: PCA9685, ch: int) -> list[int]:
    """LEDn_ON_L, ON_H, OFF_L, OFF_H of channel `ch` as the board holds them."""
    return list(board.regs[0x06 + 4 * ch:0x0A + 4 * ch])


def all_full_off(board: PCA9685) -> bool:
    return all(board.full_off(ch) and board.pulse_us(ch) is None for ch in range(16))


# -- registers ------------------------------------------------------------------------------------------

def test_prescale_for_50_hz_is_121_and_configure_leaves_the_oscillator_running(rig):
    assert prescale(50.0) == 121  # 25 MHz / (4096 · 50) − 1 = 121.07
    board, d, _ = board_and_driver(rig)
    d.open()
    d.configure()
    assert board.regs[0xFE] == 121
    assert board.regs[0x00] == 0x20 and board.regs[0x01] == 0x04  # AI, awake; totem-pole outputs
    assert all_full_off(board)
    d.close()


def test_a_goal_is_exactly_the_led_registers_of_its_pulse_at_50_hz(rig):
    board, d, _ = board_and_driver(rig)
    d.open()
    d.configure()
    # at PRE_SCALE 121 the period is 4096 · 122 / 25 MHz = 19.988 ms: 1 count = 4.880 µs;
    # 1500 µs = 307.38 counts → 307 = 0x133; 500 µs → 102 = 0x066; 2500 µs → 512 = 0x200
    goal = np.full(12, 1500)
    goal[0], goal[11] = 500, 2500
    d.write_goal(goal)
    assert led(board, 3) == [0x00, 0x00, 0x00, 0x10]  # torque off: a goal is kept, not sent (reset value)
    d.torque(True)
    assert led(board, 0) == [0x00, 0x00, 0x66, 0x00]
    assert led(board, 5) == [0x00, 0x00, 0x33, 0x01]
    assert led(board, 11) == [0x00, 0x00, 0x00, 0x02]
    assert board.pulse_us(5) == pytest.approx(307 * 4096 * 122 / 25e6 / 4096 * 1e6)
    d.torque(False)
    assert all_full_off(board)
    d.close()


def test_scattered_channels_go_out_in_one_block_per_run_of_adjacent_channels(rig):
    bus = rig.buses[0]
    spec = dataclasses.replace(bus, servos=tuple(dataclasses.replace(s, id=ch) for s, ch in
                                                 zip(bus.servos[:4], (0, 1, 5, 15))))
    board = PCA9685()
    i2c = Logged({0x40: board})
    d = PCA9685Driver(spec, serial_factory=lambda: i2c)
    d.open()
    d.configure()
    d.torque(True)
    d.write_goal(np.array([1000, 1500, 2000, 1200]))
    # 1000 µs → 204.92 → 205 = 0xCD; 2000 µs → 409.84 → 410 = 0x19A; 1200 µs → 245.90 → 246 = 0xF6
    assert i2c.blocks == [(0x06, [0, 0, 0xCD, 0, 0, 0, 0x33, 0x01]), (0x1A, [0, 0, 0x9A, 0x01]),
                          (0x42, [0, 0, 0xF6, 0])]
    assert [board.pulse_us(ch) is None for ch in (0, 1, 2, 5, 15)] == [False, False, True, False, False]
    d.close()
    assert all_full_off(board)


def test_check_describes_the_pwm_bus(capsys):
    assert main(["check", str(resolve_rig("pwm_quadruped"))]) == 0
    assert "bus main: pca9685 PWM at 50 Hz on /dev/i2c-1, 12 servos (MG996R)" in capsys.readouterr().out


def test_the_emulated_board_keeps_prescale_outside_sleep_and_fans_all_led_out():
    board = PCA9685()
    i2c = EmulatedSMBus({0x40: board})
    i2c.write_byte_data(0x40, 0x00, 0x20)  # awake, AI
    i2c.write_byte_data(0x40, 0xFE, 3)
    assert board.regs[0xFE] == 0x1E  # ignored while awake (§7.3.5)
    i2c.write_i2c_block_data(0x40, 0xFA, [1, 0, 0x34, 0x01])
    assert all(led(board, ch) == [1, 0, 0x34, 0x01] for ch in range(16))
    assert i2c.read_i2c_block_data(0x40, 0xFA, 4) == [0, 0, 0, 0]
    with pytest.raises(OSError) as e:
        i2c.read_byte_data(0x41, 0x00)
    assert e.value.errno == errno.EREMOTEIO


def test_servo_motion_follows_the_pulse_at_hobby_speed():
    now = [0.0]
    board = PCA9685(clock=lambda: now[0])
    i2c = EmulatedSMBus({0x40: board})
    i2c.write_byte_data(0x40, 0x00, 0x20)
    i2c.write_i2c_block_data(0x40, 0x06, [0, 0, 0x33, 0x01])  # channel 0: 1500 µs (at the reset 200 Hz: 366 µs)
    assert board.position_us(0) == pytest.approx(board.pulse_us(0))
    target = board.pulse_us(0)
    i2c.write_i2c_block_data(0x40, 0x06, [0, 0, 0x00, 0x04])  # 1024 counts: a longer pulse
    now[0] = 0.01
    assert board.position_us(0) == pytest.approx(target + 0.01 * 2000 / 180 * 60 / 0.17)


def test_port_names_the_bus_and_an_optional_address():
    assert parse_port("/dev/i2c-1") == ("/dev/i2c-1", 0x40)
    assert parse_port("/dev/i2c-1@0x41") == ("/dev/i2c-1", 0x41)
    with pytest.raises(PodaError, match="0x03..0x77"):
        parse_port("/dev/i2c-1@0x99")


# -- through the stream -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def frames(rig):
    return list(Engine(rig.figure, gait="walk", period=2.5, rate_hz=RATE).run(0.6))


class Logged(EmulatedSMBus):
    """A bus that keeps every block write (register, bytes): what went over the wire."""

    def __init__(self, devices):
        super().__init__(devices)
        self.blocks: list[tuple[int, list[int]]] = []

    def write_i2c_block_data(self, addr, reg, data):
        self.blocks.append((reg, list(data)))
        super().write_i2c_block_data(addr, reg, data)


def goals_sent(blocks: list[tuple[int, list[int]]]) -> np.ndarray:
    """(k, 12) OFF counts of every full goal written: blocks from LED0 (channels 0-7) and LED8 (8-11)."""
    out, row = [], {}
    for reg, data in blocks:
        first = (reg - 0x06) // 4
        for k in range(len(data) // 4):
            assert data[4 * k:4 * k + 2] == [0, 0]  # every pulse starts at count 0
            row[first + k] = data[4 * k + 2] | data[4 * k + 3] << 8
        if len(row) == 12:
            out.append([row[ch] for ch in CHANNELS])
            row = {}
    return np.array(out)


def test_goals_through_the_stream_are_the_rigs_conversion_and_torque_ends_off(rig, frames, stream_clock):
    board, d, i2c = board_and_driver(rig, Logged)
    with Stream(rig, [d], StreamOptions(rate_hz=RATE, soft_start_s=0.1)) as s:
        s.open()
        start = s.present_at_start
        result = s.run(frames)
    assert result.reason == "end" and result.exit_code == 0
    # no feedback: the stream began at the figure's reference pose, not at a position read back
    assert np.array_equal(start, rig.join(rig.to_ticks(rig.figure.reference_q)))
    a = s.arrays()
    # each frame's goal is the rig's µs for its angles, and on the wire its counts at 50.03 Hz
    q = np.array([f.q for f in frames])
    assert np.array_equal(a["cmd_ticks"][-1], rig.join(rig.to_ticks(q[-1])))
    counts = np.rint(a["cmd_ticks"] * 1e-6 * 25e6 / (4096 * 122) * 4096).astype(int)
    assert np.array_equal(goals_sent(i2c.blocks)[-len(counts):], counts)
    assert np.isnan(a["q_meas"]).all()  # nothing read back
    assert all_full_off(board)


class Flaky(EmulatedSMBus):
    """A bus whose block transfers 40..139 are NACKed (the goals; close's one-byte all-off still passes)."""

    n = 0

    def write_i2c_block_data(self, addr, reg, data):
        self.n += 1
        if 40 <= self.n < 140:
            raise OSError(errno.EREMOTEIO, "Remote I/O error")
        super().write_i2c_block_data(addr, reg, data)


def test_a_fault_stops_the_stream_and_every_channel_ends_full_off(rig, frames, stream_clock):
    board, d, i2c = board_and_driver(rig, Flaky)
    with Stream(rig, [d], StreamOptions(rate_hz=RATE, soft_start_s=0.1)) as s:
        s.open()
        result = s.run(frames)
    assert result.reason == "fault" and result.exit_code == EXIT_FAULT
    assert "failed in 5 frames in a row" in result.message and s.faults.events[-1].kind == "timeout"
    assert 40 <= i2c.n < 140  # stopped while the goals were lost
    assert all_full_off(board)


def test_a_board_absent_at_its_address_is_one_line_naming_the_bus_and_address(rig):
    i2c = EmulatedSMBus({0x41: PCA9685()})  # jumpered to 0x41; the rig's port says 0x40
    d = PCA9685Driver(rig.buses[0], serial_factory=lambda: i2c)
    with Stream(rig, [d], StreamOptions(rate_hz=RATE, soft_start_s=0.1)) as s, pytest.raises(PodaError) as e:
        s.open()
    line = str(e.value)
    assert line.startswith("bus 'main': no device answers at I²C bus /dev/i2c-1, address 0x40 (") and "\n" not in line
    assert "address jumpers" in line and "i2cdetect -y 1" in line


def test_reads_are_refused_not_invented(rig):
    _, d, _ = board_and_driver(rig)
    d.open()
    with pytest.raises(BusFault, match="no position"):
        d.read_present()
    d.close()


@pytest.mark.slow  # a real-time run of the CLI
def test_walk_on_the_emulated_board_says_there_is_no_feedback(capsys):
    assert main(["walk", "servo_quadruped", "--rig", "pwm_quadruped", "--port", "emulated", "--seconds", "0.3",
                 "--soft-start", "0.1"]) == 0
    err = capsys.readouterr().err
    assert err.count("has no position feedback") == 1
