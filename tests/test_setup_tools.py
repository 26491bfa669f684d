"""`poda setup`: servos found at every baud, one given a new id and baud and found again, the refusals
(a shared id, a taken id, ids and bauds the protocol or model cannot take), the LED blink. Against
emulated buses on a pty (sim/bus.py: a servo hears only a host at its Baud Rate register's baud)."""

from __future__ import annotations

import io
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from poda_hw.cli import main
from poda_hw.drivers.models import MODELS
from poda_hw.sim.bus import EmulatedBus

POD = Path(sys.executable).with_name("poda")
FAST = ["--latency-timer-ms", "16"]  # the SDKs' own default: reply windows that ride through load
#: (protocol flag, model, old baud, new baud) per SDK
CASES = [pytest.param("2", "XL430-W250", 57600, 1_000_000, marks=pytest.mark.dynamixel, id="2.0"),
         pytest.param("1", "AX-12A", 1_000_000, 115200, marks=pytest.mark.dynamixel, id="1.0"),
         pytest.param("sts", "STS3215", 1_000_000, 500_000, marks=pytest.mark.feetech, id="sts")]
PROTOCOL = {"2": "2.0", "1": "1.0", "sts": "sts", "scs": "scs"}


def setup(port: str, *args: str) -> int:
    return main(["setup", "--port", port, *FAST, *args])


def one_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.slow
@pytest.mark.parametrize("protocol, model, old_baud, new_baud", CASES)
def test_setup_changes_a_servos_id_and_baud_and_finds_it_again(protocol, model, old_baud, new_baud, capsys):
    with EmulatedBus(PROTOCOL[protocol], {1: model, 7: model}, instant=True, baud=old_baud) as bus:
        port = bus.open_pty()
        servo = bus.servo(1)
        servo.write(*MODELS[model].torque_enable, 1)  # EEPROM writes need torque off: setup turns it off
        assert setup(port, "--protocol", protocol, "--id", "1", "--new-id", "5", "--new-baud", str(new_baud),
                     "--yes") == 0
        out = capsys.readouterr()
        assert out.out.split()[:2] == ["5", model] and f"{new_baud} baud" in out.out
        assert f"--id 5 --baud {new_baud} --new-id 1 --new-baud {old_baud}" in out.err  # the undo
        assert (servo.id, servo.baud_bps(), servo.torque_enabled) == (5, new_baud, False)
        if MODELS[model].lock is not None:
            assert servo.read(*MODELS[model].lock) == 1  # locked again
        servo.reboot()  # written to EEPROM (Feetech: saved to flash, with Lock off)
        assert (servo.id, servo.baud_bps()) == (5, new_baud)
        bus.step(1.0)  # past the boot
        # listed again at every baud: the changed servo at its new id and baud, the other untouched
        assert setup(port, "--protocol", protocol, "--ids", "1,5,7") == 0
        found = sorted((int(ln.split()[0]), int(ln.split()[-2])) for ln in capsys.readouterr().out.splitlines())
        assert found == sorted([(5, new_baud), (7, old_baud)])


@pytest.mark.slow
@pytest.mark.dynamixel
@pytest.mark.feetech
def test_setup_lists_every_protocol_without_protocol(capsys):
    # the STS3215 answers Dynamixel 1.0 and SCS pings too (one framing): listed once, as what it is
    with EmulatedBus("2.0", {3: "XL430-W250"}, instant=True, baud=115200) as dxl, \
            EmulatedBus("sts", {4: "STS3215"}, instant=True, baud=500_000) as sts:
        for bus, (sid, proto, baud) in ((dxl, (3, "2.0", 115200)), (sts, (4, "sts", 500_000))):
            assert setup(bus.open_pty(), "--ids", "3,4") == 0
            (line,) = capsys.readouterr().out.splitlines()
            assert line.split()[0] == str(sid) and f"protocol {proto}" in line and f"{baud} baud" in line


@pytest.mark.parametrize("protocol, model, old_baud, new_baud", CASES)
def test_setup_refuses_an_id_two_servos_share(protocol, model, old_baud, new_baud, capsys):
    with EmulatedBus(PROTOCOL[protocol], {1: model, 2: model}, instant=True, baud=old_baud) as bus:
        bus.servo(2).write(*MODELS[model].id_reg, 1)  # two new servos, both id 1
        assert setup(bus.open_pty(), "--protocol", protocol, "--id", "1", "--new-id", "5", "--yes") == 1
        line = one_line(capsys)
        assert line.startswith("poda setup: --id 1: more than one servo answers at id 1")
        assert [s.id for s in bus.servos] == [1, 1] and bus.stats["collisions"] > 0


@pytest.mark.dynamixel
@pytest.mark.parametrize("taken_baud", [57600, 1_000_000], ids=["old baud", "new baud"])
def test_setup_refuses_a_new_id_that_is_taken(taken_baud, capsys):
    with EmulatedBus("2.0", {1: "XL430-W250"}, instant=True, baud=57600) as bus:
        bus.add_servo(5, "XL430-W250", instant=True).write(8, 1, MODELS["XL430-W250"].baud_code(taken_baud))
        port = bus.open_pty()
        assert setup(port, "--protocol", "2", "--id", "1", "--new-id", "5", "--new-baud", "1000000", "--yes") == 1
        line = one_line(capsys)
        assert "--new-id 5: id 5 is taken" in line and f"{taken_baud} baud" in line
        assert bus.servo(1).baud_bps() == 57600


@pytest.mark.dynamixel
@pytest.mark.parametrize("answer, changed", [("n\n", False), ("y\n", True), ("", False)])
def test_setup_asks_before_it_writes(answer, changed, monkeypatch, capsys):
    with EmulatedBus("2.0", {1: "XL430-W250"}, instant=True) as bus:
        port = bus.open_pty()
        monkeypatch.setattr("sys.stdin", io.StringIO(answer))
        code = setup(port, "--protocol", "2", "--id", "1", "--new-id", "2", "--baud", "1000000")
        assert code == (0 if changed else 1)
        assert bus.servos[0].id == (2 if changed else 1)
        err = capsys.readouterr().err
        assert "Change servo 1 (XL430-W250, 1000000 baud) to id 2, 1000000 baud? [y/N]" in err
        if answer == "":
            assert "pass --yes" in err


@pytest.mark.parametrize("args, flag, why", [
    pytest.param(["--protocol", "2", "--id", "1", "--new-id", "253"], "--new-id 253", "ids run 0..252",
                 marks=pytest.mark.dynamixel),
    pytest.param(["--protocol", "2", "--id", "1", "--new-baud", "4500000"], "--new-baud 4500000",
                 "dynamixel_sdk cannot open a port at 4500000 baud", marks=pytest.mark.dynamixel),
    pytest.param(["--protocol", "2", "--id", "1", "--new-baud", "1234"], "--new-baud 1234",
                 "no protocol 2.0 servo poda can reach", marks=pytest.mark.dynamixel),
    pytest.param(["--protocol", "1", "--id", "1", "--new-baud", "2000000"], "--new-baud 2000000",
                 "bauds: 9600, 19200, 57600, 115200, 500000, 1000000", marks=pytest.mark.dynamixel),
    pytest.param(["--protocol", "sts", "--id", "1", "--new-baud", "76800"], "--new-baud 76800",
                 "the STS3215 can run at it, but scservo_sdk cannot open", marks=pytest.mark.feetech),
    pytest.param(["--protocol", "sts", "--blink", "254"], "--blink", "254", marks=pytest.mark.feetech),
    pytest.param(["--id", "1", "--new-id", "2"], "--protocol", "say which protocol"),
    pytest.param(["--new-id", "2"], "--new-id", "--id"),
    pytest.param(["--protocol", "2", "--id", "1"], "--new-id/--new-baud", "nothing to change",
                 marks=pytest.mark.dynamixel),
])
def test_setup_refuses_an_id_or_baud_the_protocol_or_model_cannot_take(args, flag, why, capsys):
    with EmulatedBus("2.0", {1: "XL430-W250"}, instant=True) as bus:
        assert setup(bus.open_pty(), *args, "--yes") == 1
        line = one_line(capsys)
        assert flag in line and why in line
        assert bus.servos[0].id == 1 and bus.servos[0].baud_bps() == 1_000_000


@pytest.mark.feetech
def test_setup_writes_feetechs_own_baud_codes_below_115200(capsys):
    """Baud Rate 6 = 57 600, 7 = 38 400 (Feetech's SMS_STS.h and memory table; drivers/models.py)."""
    with EmulatedBus("sts", {1: "STS3215"}, instant=True) as bus:
        port = bus.open_pty()
        for baud, code in ((57600, 6), (38400, 7)):
            assert setup(port, "--protocol", "sts", "--id", "1", "--new-baud", str(baud), "--yes") == 0
            assert (bus.servo(1).read(6, 1), bus.servo(1).baud_bps()) == (code, baud)
            assert f"{baud} baud" in capsys.readouterr().out


@pytest.mark.dynamixel
def test_setup_names_an_id_nothing_answers_at(capsys):
    with EmulatedBus("2.0", {1: "XL430-W250"}, instant=True) as bus:
        assert setup(bus.open_pty(), "--protocol", "2", "--id", "9", "--new-id", "2", "--baud", "1000000") == 1
        assert "no protocol 2.0 servo answers at id 9 at 1000000 baud" in one_line(capsys)


@pytest.mark.dynamixel
def test_setup_blinks_a_servos_led_and_leaves_it_off(monkeypatch, capsys):
    monkeypatch.setattr("poda_hw.cli.setup.BLINK_HALF_S", 0.01)
    led = MODELS["XL430-W250"].led
    with EmulatedBus("2.0", {1: "XL430-W250", 2: "XL430-W250"}, instant=True) as bus:
        assert setup(bus.open_pty(), "--protocol", "2", "--blink", "2", "--baud", "1000000") == 0
        # Protocol 2.0 write: FF FF FD 00 ID LEN LEN 03 ADDR ADDR DATA CRC CRC
        writes = [(p[4], p[10]) for p in bus.requests() if p[7] == 0x03 and p[8] == led[0]]
        assert writes[:2] == [(2, 1), (2, 0)] and len(writes) == 11  # five blinks and off once more
        assert bus.servo(2).read(*led) == 0 and bus.servo(1).read(*led) == 0


@pytest.mark.feetech
def test_setup_says_a_feetech_servo_has_no_led(capsys):
    with EmulatedBus("sts", {1: "STS3215"}, instant=True) as bus:
        assert setup(bus.open_pty(), "--protocol", "sts", "--blink", "1", "--baud", "1000000") == 1
        assert "the STS3215 has no LED" in one_line(capsys)


# -- poda scan without --protocol ----------------------------------------------------------------------

@pytest.mark.dynamixel
@pytest.mark.feetech
@pytest.mark.parametrize("model, protocol", [("XL430-W250", "2.0"), ("AX-12A", "1.0"), ("STS3215", "sts"),
                                             ("SCS0009", "scs")])
def test_scan_without_protocol_tries_each_and_says_which_answered(model, protocol, capsys):
    assert main(["scan", "--port", "emulated", "--servos", f"2-3:{model}", "--ids", "0-4"]) == 0
    out = capsys.readouterr()
    lines = out.out.splitlines()
    assert [ln.split()[:2] for ln in lines] == [["2", model], ["3", model]]
    assert all(ln.endswith(f"protocol {protocol}") for ln in lines)
    assert out.err.strip().endswith(f"protocol {protocol} answered")


@pytest.mark.dynamixel
@pytest.mark.feetech
def test_scan_without_protocol_names_those_its_baud_rules_out(capsys):
    assert main(["scan", "--port", "emulated", "--servos", "1:XL430-W250", "--baud", "2000000", "--ids", "1"]) == 0
    err = capsys.readouterr().err
    assert "protocol 2.0 answered (sts, scs: its SDK cannot open 2000000 baud)" in err



@pytest.mark.slow
@pytest.mark.feetech
def test_setup_on_a_poda_emulate_bus_moves_a_servo_to_a_new_id_and_baud():
    proc = subprocess.Popen([str(POD), "emulate", "sts_quadruped", "--instant"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/pts/")

        def poda(*args: str) -> subprocess.CompletedProcess:
            return subprocess.run([str(POD), "setup", "--port", port, "--protocol", "sts", *args],
                                  capture_output=True, text=True, timeout=120)
        r = poda("--id", "12", "--baud", "1000000", "--new-id", "13", "--new-baud", "500000", "--yes")
        assert r.returncode == 0, r.stderr
        r = poda("--ids", "11-13")
        found = sorted((int(ln.split()[0]), int(ln.split()[-2])) for ln in r.stdout.splitlines())
        assert found == [(11, 1_000_000), (13, 500_000)]
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=10)


@pytest.mark.dynamixel
@pytest.mark.parametrize("ids, listed", [
    # dynamixel_sdk's broadcastPing skips a status whose CRC fails: the shared id is missing, not named
    (list(range(10)), [(3, False, "XM430-W350")]),
    ([1, 3], [(1, True, "?"), (3, False, "XM430-W350")])], ids=["broadcast ping", "one by one"])
def test_a_shared_id_is_listed_as_colliding_and_the_others_as_they_are(ids, listed):
    from poda_hw.cli._servo_bus import bus as open_bus
    from poda_hw.cli._servo_bus import find
    with EmulatedBus("2.0", {1: "XL430-W250", 2: "XL430-W250", 3: "XM430-W350"}, instant=True) as em:
        em.servo(2).write(7, 1, 1)  # servo 2 given id 1: both answer at id 1
        port = em.open_pty()
        with open_bus(port, "2.0", 1_000_000) as drv:
            found = find(drv, ids, 1_000_000)
    assert [(f.info.id, f.collided, f.info.model) for f in found] == listed
    assert em.stats["collisions"] >= 1
    assert not found[0].collided or "replies collide" in found[0].line()


@pytest.mark.dynamixel
def test_setup_lists_at_one_baud_when_given(capsys):
    with EmulatedBus("2.0", {2: "XL430-W250"}, instant=True, baud=57600) as bus:
        port = bus.open_pty()
        assert setup(port, "--protocol", "2", "--ids", "1-3", "--baud", "1000000") == 1
        assert setup(port, "--protocol", "2", "--ids", "1-3", "--baud", "57600") == 0
        assert capsys.readouterr().out.split()[:2] == ["2", "XL430-W250"]
        assert setup(port, "--ids", "1-3", "--baud", "4500000") == 1
        assert "--baud 4500000: no servo poda can reach runs at it" in one_line(capsys)
