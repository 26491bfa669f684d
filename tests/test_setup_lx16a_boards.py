"""`poda setup` for the LX-16A (its id changed and found again through its own commands; its baud is
fixed) and for the boards of hobby PWM servos (no ids: the PCA9685s that answer on an I²C bus, a
Maestro's model and error register). Against the emulated devices: sim/lx16a.py on a pty,
sim/pca9685.py behind an smbus2.SMBus-like object, sim/maestro.py on a pty."""

from __future__ import annotations

import time

import pytest

from poda_hw.cli import main
from poda_hw.sim.bus import EmulatedBus
from poda_hw.sim.maestro import EmulatedMaestro
from poda_hw.sim.pca9685 import PCA9685, EmulatedSMBus
from tests.test_setup_tools import one_line, setup


@pytest.fixture
def lx16a():
    with EmulatedBus("lx16a", {1: "LX-16A", 7: "LX-16A"}, instant=True) as bus:
        yield bus, bus.open_pty()


def test_setup_gives_an_lx16a_a_new_id_and_finds_it_again(lx16a, capsys):
    bus, port = lx16a
    servo = bus.servo(1)
    servo.cmd_load(1)
    assert setup(port, "--protocol", "lx16a", "--id", "1", "--new-id", "5", "--yes") == 0
    out = capsys.readouterr()
    assert out.out.split()[:2] == ["5", "LX-16A"] and "115200 baud" in out.out
    assert "to undo: poda setup" in out.err and "--id 5" in out.err and "--new-id 1" in out.err
    assert (servo.id, servo.torque_enabled) == (5, False)  # unloaded before the ID write
    servo.reboot()  # the id is kept in the servo's flash
    assert servo.id == 5
    assert setup(port, "--protocol", "lx16a", "--ids", "1,5,7") == 0
    assert [int(line.split()[0]) for line in capsys.readouterr().out.splitlines()] == [5, 7]


@pytest.mark.parametrize("flags", [["--new-baud", "57600"], ["--baud", "1000000", "--new-id", "5"]])
def test_setup_says_the_lx16a_baud_is_fixed(lx16a, flags, capsys):
    bus, port = lx16a
    assert setup(port, "--protocol", "lx16a", "--id", "1", *flags, "--yes") == 1
    line = one_line(capsys)
    assert "protocol lx16a servos talk at 115200 baud only" in line and "fixed" in line
    assert bus.servo(1).id == 1


def test_setup_refuses_two_lx16a_at_one_id_and_a_taken_new_id(lx16a, capsys):
    bus, port = lx16a
    assert setup(port, "--protocol", "lx16a", "--id", "1", "--new-id", "7", "--yes") == 1
    assert "id 7 is taken" in one_line(capsys)
    bus.servo(7).cmd_id(1)  # two servos at id 1 (new servos all come as id 1)
    assert setup(port, "--protocol", "lx16a", "--id", "1", "--new-id", "5", "--yes") == 1
    assert "more than one servo answers at id 1" in one_line(capsys)
    assert sorted(s.id for s in bus.servos) == [1, 1]


def test_blinking_an_lx16a_flashes_its_led_and_leaves_it_as_it_was(lx16a, monkeypatch, capsys):
    bus, port = lx16a
    monkeypatch.setattr("poda_hw.cli.setup.BLINK_HALF_S", 0.0)
    assert setup(port, "--protocol", "lx16a", "--blink", "7") == 0
    deadline = time.monotonic() + 5.0  # the emulator serves the pty from its own thread: let it catch up
    while bus.stats["led_ctrl_write"] < 11 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert bus.stats["led_ctrl_write"] == 11  # off and on again five times, then as it was
    assert all(s.led_off == 0 for s in bus.servos)


# -- boards of hobby PWM servos -------------------------------------------------------------------------

@pytest.fixture
def i2c_boards(monkeypatch):
    """Two PCA9685s on the emulated I²C bus, at 0x40 (as at power-up) and 0x41 (configured for 50 Hz)."""
    boards = {0x40: PCA9685(), 0x41: PCA9685()}
    monkeypatch.setattr("smbus2.SMBus", lambda path: EmulatedSMBus(boards))
    i2c = EmulatedSMBus(boards)
    i2c.write_byte_data(0x41, 0xFE, 121)  # PRE_SCALE for 50 Hz, written asleep
    i2c.write_byte_data(0x41, 0x00, 0x20)  # awake, auto-increment
    return boards


def test_setup_lists_the_pca9685s_that_answer_with_their_frequency(i2c_boards, capsys):
    assert main(["setup", "--port", "/dev/i2c-1", "--board", "pca9685"]) == 0
    out = capsys.readouterr()
    rows = out.out.splitlines()
    assert [r.split()[0] for r in rows] == ["0x40", "0x41"]
    assert "PRE_SCALE 30 (196.9 Hz)" in rows[0] and "asleep" in rows[0] and 'port = "/dev/i2c-1"' in rows[0]
    assert "PRE_SCALE 121 (50.0 Hz)" in rows[1] and "awake" in rows[1] and 'port = "/dev/i2c-1@0x41"' in rows[1]
    assert "2 PCA9685 board(s) on /dev/i2c-1" in out.err


def test_setup_of_an_absent_pca9685_address_is_one_line_naming_the_bus_and_address(i2c_boards, capsys):
    assert main(["setup", "--port", "/dev/i2c-1@0x44", "--board", "pca9685"]) == 1
    line = one_line(capsys)
    assert "no device answers at I²C bus /dev/i2c-1, address 0x44" in line


@pytest.mark.parametrize("model, last", [("Micro Maestro 6", 5), ("Mini Maestro 12", 11), ("Mini Maestro 24", 23)])
def test_setup_names_the_maestro_and_its_errors_then_clears_them(model, last, capsys):
    m = EmulatedMaestro(model)
    try:
        port = m.open_pty()
        m.errors = 0x10 | 0x02  # left by an earlier session: a protocol error and an overrun
        assert main(["setup", "--port", port, "--board", "maestro"]) == 0
        row = capsys.readouterr().out.strip()
        assert row == f"{port}  {model}  channels 0-{last}  errors: serial overrun error, serial protocol error"
        assert m.errors == 0  # read and cleared, the probe's own protocol error too
        assert main(["setup", "--port", port + "@12", "--board", "maestro"]) == 0  # the Pololu protocol
        assert capsys.readouterr().out.strip().endswith("errors: none")
    finally:
        m.close()


@pytest.mark.parametrize("flag", [["--id", "3"], ["--protocol", "sts"], ["--new-id", "2"]])
def test_a_board_has_no_ids_to_set(flag, capsys):
    assert main(["setup", "--port", "/dev/ttyACM0", "--board", "maestro", *flag]) == 1
    assert "have no ids or bauds to set (a servo is the channel it is plugged into" in one_line(capsys)
