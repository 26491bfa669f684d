"""`poda setup --board pca9685|maestro --port P`: what setting up means on a board of hobby PWM servos.

Hobby servos have no id and answer nothing: a servo is the board channel it is plugged into (the rig's
`id`), so there is nothing to write to it. What can be checked is the board:

- PCA9685 (`--port /dev/i2c-1`; `/dev/i2c-1@0x41`: that address only): each address a PCA9685 can take
  (0x40 + its address pins A5..A0: 0x40-0x77; NXP PCA9685 data sheet §7.1.1) is asked for MODE1 and
  PRE_SCALE, and each board that answers is listed with its output frequency and whether it sleeps
  (MODE1 SLEEP, its reset state: nothing has configured it since power-up). 0x70 is skipped: it is every
  PCA9685's LED All Call address at reset (§7.1.2), which all boards answer at once. A board at
  another address than 0x40 goes in the rig's port as `/dev/i2c-1@0x41`. Each board found is left with
  every channel full off (the driver's close: torque off).
- Pololu Maestro (`--port /dev/ttyACM0`, the Command Port; `@N`: the Pololu protocol to device N): its
  error register is read (Get Errors, which clears it) and listed by name, then its model is found by
  Get Position of each model's last channel (a channel it lacks is a serial protocol error, which sends
  every channel home — off by default: do this with the servos at rest; the error is cleared after).
"""

from __future__ import annotations

import sys

from ..drivers.base import BusFault, BusSpec
from ..drivers.registry import load_driver
from ..errors import PodaError

BOARDS = ("pca9685", "maestro")
#: the addresses a PCA9685 can take (0x40 + A5..A0, below the I²C-reserved 0x78), but its All Call 0x70
PCA9685_ADDRESSES = [a for a in range(0x40, 0x78) if a != 0x70]


def run(args) -> int:
    for flag, value in (("--protocol", args.protocol), ("--id", args.old_id), ("--new-id", args.new_id),
                        ("--new-baud", args.new_baud), ("--blink", args.blink), ("--ids", args.ids)):
        if value is not None:
            raise PodaError(f"{flag}: hobby PWM servos on a {args.board} have no ids or bauds to set "
                            "(a servo is the channel it is plugged into: the rig's id)")
    return pca9685(args.port) if args.board == "pca9685" else maestro(args.port, args.baud or 9600)


def pca9685(port: str) -> int:
    from ..drivers.pca9685 import COUNTS, OSC_HZ, SLEEP
    path, at, addr = port.partition("@")
    addresses = [int(addr, 0)] if at else PCA9685_ADDRESSES
    cls = load_driver("pca9685")
    found = 0
    for a in addresses:
        drv = cls(BusSpec("setup", "pca9685", f"{path}@0x{a:02X}"))
        drv.open()
        try:
            mode1, pre = drv.state()
        except BusFault as f:
            if f.kind != "timeout" or len(addresses) == 1:
                raise PodaError(str(f)) from None
            continue
        finally:
            drv.close()
        found += 1
        hz = OSC_HZ / (COUNTS * (pre + 1))  # §7.3.5
        state = "asleep (as at power-up: not configured yet)" if mode1 & SLEEP else "awake"
        rig_port = path if a == 0x40 else f"{path}@0x{a:02X}"
        print(f"0x{a:02X}  PCA9685  channels 0-15  PRE_SCALE {pre} ({hz:.1f} Hz)  MODE1 0x{mode1:02X} {state}  "
              f"port = \"{rig_port}\"")
    print(f"{found} PCA9685 board(s) on {path}" + ("" if found else
          ": check VCC, SDA/SCL and the address jumpers (i2cdetect lists what answers)"), file=sys.stderr)
    return 0 if found else 1


def maestro(port: str, baud: int) -> int:
    drv = load_driver("maestro")(BusSpec("setup", "maestro", port, baud))
    drv.open()
    try:
        errors = drv.errors()
        model = drv.board_model()
    except BusFault as f:
        raise PodaError(str(f)) from None
    finally:
        drv.close()
    if model is None:
        raise PodaError(f"{port}: a Maestro answers but not even channel 5: is it a Maestro?")
    last = load_driver("maestro").boards[model]
    print(f"{port}  {model}  channels 0-{last}  errors: {', '.join(errors) if errors else 'none'}")
    print(f"the Maestro on {port} answers; its error register was read and cleared", file=sys.stderr)
    return 0
