"""Drivers as plug-ins: the entry-point registry, a third-party driver, and the null/record drivers."""

from __future__ import annotations

import dataclasses
import sys
import textwrap

import numpy as np
import pytest

from poda_hw.bridge.rig import load_rig, resolve_rig
from poda_hw.drivers.base import BusSpec, Driver
from poda_hw.drivers.null import NullDriver
from poda_hw.drivers.record import RecordDriver
from poda_hw.drivers.registry import driver_names, load_driver
from poda_hw.errors import PodaError

THIRD_PARTY = '''
from poda_hw.drivers.null import NullDriver


class EchoDriver(NullDriver):
    """A user's driver: an ideal bus that also remembers every frame."""

    def open(self):
        super().open()
        self.sent = []

    def write_goal(self, ticks):
        super().write_goal(ticks)
        self.sent.append(list(ticks))


class NotADriver:
    pass
'''


@pytest.fixture
def third_party(tmp_path, monkeypatch):
    """Install a package the way pip would: a module plus a .dist-info with entry_points.txt."""
    (tmp_path / "echo_bus.py").write_text(THIRD_PARTY)
    info = tmp_path / "echo_bus-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: echo-bus\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(textwrap.dedent("""\
        [poda_hw.drivers]
        echo = echo_bus:EchoDriver
        broken = echo_bus:NotADriver
        missing = echo_bus_nonexistent:Driver
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    sys.modules.pop("echo_bus", None)


def test_built_in_drivers_are_entry_points():
    assert {"dynamixel", "feetech", "null", "record"} <= set(driver_names())
    assert load_driver("null") is NullDriver and load_driver("record") is RecordDriver


def test_unknown_driver_names_the_installed_ones():
    with pytest.raises(PodaError) as e:
        load_driver("nonesuch")
    assert "unknown driver 'nonesuch'" in str(e.value) and "dynamixel" in str(e.value)


def test_a_third_party_driver_is_found_and_drives_a_rig(third_party):
    cls = load_driver("echo")
    assert issubclass(cls, Driver) and cls.__module__ == "echo_bus"
    text = resolve_rig("dxl_quadruped").read_text()
    text = text.replace('driver = "dynamixel"', 'driver = "echo"').replace('protocol = "2.0"\n', "")
    path = third_party / "echo_rig.toml"
    path.write_text(text.replace('baud = 1_000_000', 'baud = 12345'))  # echo declares no baud list
    rig = load_rig(path)
    d = cls(rig.buses[0])
    d.open()
    (ticks,) = rig.to_ticks(rig.figure.reference_q)
    d.write_goal(ticks)
    assert d.sent == [ticks.tolist()]
    np.testing.assert_array_equal(d.read_present(), ticks)


@pytest.mark.parametrize("name, why", [("broken", "is not a poda_hw Driver"), ("missing", "failed to load")])
def test_a_bad_plug_in_is_a_clear_error(third_party, name, why):
    with pytest.raises(PodaError) as e:
        load_driver(name)
    assert why in str(e.value) and name in str(e.value)


def test_a_missing_sdk_names_the_extra(monkeypatch):
    from poda_hw.drivers.dynamixel import DynamixelDriver
    from poda_hw.drivers.feetech import FeetechDriver
    monkeypatch.setitem(sys.modules, "dynamixel_sdk", None)  # import fails as if not installed
    monkeypatch.setitem(sys.modules, "scservo_sdk", None)
    for cls, extra in ((DynamixelDriver, "dynamixel"), (FeetechDriver, "feetech")):
        with pytest.raises(PodaError) as e:
            cls(BusSpec("main", extra, "/dev/null", 1_000_000, cls.protocols[0])).open()
        assert f"pip install 'poda_hw[{extra}]'" in str(e.value)


def test_the_engine_modules_do_not_import_an_sdk():
    import subprocess
    code = ("import sys; import poda_hw.bridge.rig, poda_hw.drivers.dynamixel, poda_hw.drivers.feetech; "
            "print(any(m in sys.modules for m in ('dynamixel_sdk', 'scservo_sdk', 'serial')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_null_driver_is_an_ideal_bus():
    rig = load_rig("dxl_quadruped")
    d = NullDriver(rig.buses[0])
    d.open()
    np.testing.assert_array_equal(d.read_present(), np.full(12, 2048))
    d.torque(True)
    d.write_goal(np.arange(12) + 2000)
    np.testing.assert_array_equal(d.read_present(), np.arange(12) + 2000)
    assert d.close() == [] and not d.torque_on


def test_record_driver_writes_the_ticks_it_is_sent(tmp_path):
    rig = load_rig("sts_quadruped")
    out = tmp_path / "ticks.npz"
    import dataclasses
    d = RecordDriver(dataclasses.replace(rig.buses[0], driver="record", port=str(out)))
    d.open()
    frames = [rig.to_ticks(rig.figure.reference_q * s)[0] for s in (0.0, 0.5, 1.0)]
    d.torque(True)
    for t in frames:
        d.write_goal(t)
    assert d.close() == []
    data = np.load(out)
    np.testing.assert_array_equal(data["ticks"], np.array(frames))
    np.testing.assert_array_equal(data["ids"], np.arange(1, 13))
    assert data["torque"].tolist() == [True, True, True]


def test_record_driver_refuses_a_missing_directory(tmp_path):
    d = RecordDriver(BusSpec("rec", "record", str(tmp_path / "nowhere" / "x.npz")))
    with pytest.raises(PodaError) as e:
        d.open()
    assert "nowhere" in str(e.value)


def test_record_driver_close_returns_a_failed_write_as_a_fault(tmp_path):
    """close never raises: a file it cannot write is a `port` fault naming it, and the bus is closed."""
    out_dir = tmp_path / "gone"
    out_dir.mkdir()
    rig = load_rig("dxl_quadruped")
    d = RecordDriver(dataclasses.replace(rig.buses[0], driver="record", port=str(out_dir / "x.npz")))
    d.open()
    d.torque(True)
    d.write_goal(np.full(12, 2048))
    out_dir.rmdir()
    faults = d.close()
    assert [(f.bus, f.servo_id, f.kind) for f in faults] == [("main", None, "port")]
    assert "x.npz" in str(faults[0]) and not d.torque_on


def test_record_driver_never_opened_closes_quietly(tmp_path):
    d = RecordDriver(BusSpec("rec", "record", str(tmp_path / "x.npz")))
    assert d.close() == [] and not (tmp_path / "x.npz").exists()

