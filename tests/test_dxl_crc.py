"""The Protocol 2.0 CRC the Dynamixel driver gives dynamixel_sdk's packet handler (drivers/dxl_crc.py)
is the SDK's own function: the same result for the same arguments."""

from __future__ import annotations

import random

import pytest

from poda_hw.drivers.dxl_crc import update_crc

sdk = pytest.importorskip("dynamixel_sdk", reason="dynamixel_sdk not installed: pip install 'poda_hw[dynamixel]'")
pytestmark = pytest.mark.dynamixel


def test_the_check_value_of_crc16_buypass():
    assert update_crc(0, list(b"123456789"), 9) == 0xFEE8     # the catalogue's check for CRC-16/BUYPASS


def test_it_equals_the_sdks_updatecrc_on_random_packets_and_running_crcs():
    ph = sdk.PacketHandler(2.0)
    rng = random.Random(7)
    for _ in range(3000):
        size = rng.randrange(0, 200)
        data = [rng.randrange(256) for _ in range(size + rng.randrange(3))]   # a list longer than size too
        crc = rng.randrange(65536)
        assert update_crc(crc, data, size) == ph.updateCRC(crc, data, size), (crc, size)


def test_the_driver_sets_it_on_its_own_packet_handler_and_reads_the_bus_with_it():
    from poda_hw.bridge.rig import load_rig
    from tests.conftest import rig_on_emulated_buses
    rig = load_rig("dxl_quadruped")
    (bus,), (drv,) = rig_on_emulated_buses(rig)
    drv.open()
    try:
        assert drv.ph.updateCRC is update_crc
        assert sdk.PacketHandler(2.0).updateCRC is not update_crc    # another handler keeps the SDK's
        present = drv.read_present()                                # a Fast Sync Read reply, its CRC checked
        assert present.shape == (12,)
    finally:
        drv.close()
        bus.close()
