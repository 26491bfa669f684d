"""`poda setup --port P [--protocol X]`: find servos at every baud, give one a new id and baud, blink one.

    poda setup --port P [--protocol 2|1|sts|scs] [--ids 0-252]     list every servo, at every baud
    poda setup --port P --protocol X --id OLD [--baud B] [--new-id N] [--new-baud B2] [--yes]
    poda setup --port P --protocol X --blink ID [--baud B]
    poda setup --port P --board pca9685|maestro                     the PWM boards that answer

Without `--protocol` the listing tries every protocol. `--id` changes one servo: it must be the only
servo answering at OLD (two at one id garble each other's replies: connect the new servo alone) and N
must be free at the old baud and the new one; it asks before writing (`--yes` skips the question). The
writes follow the firmware's EEPROM rules: torque off first (Dynamixel refuses EEPROM writes with torque
on), Feetech's Lock (55 / 48) off before and on again after (at the new baud: a new baud applies from
the packet after its write). Then the servo is found again at its new id and baud, and the command that
undoes the change is printed. Without `--baud` the servo's baud is found by pinging OLD at each one.
`--blink ID` flashes the servo's LED for two seconds (Dynamixel, LX-16A; Feetech servos have no LED the
host can switch). `--protocol lx16a` (HiWonder LX-16A): listing and `--id OLD --new-id N` work the same
through its own commands (SERVO_ID_READ, SERVO_ID_WRITE, SERVO_LED_CTRL_WRITE); its baud is fixed at
115 200 (its protocol has no baud setting), so `--baud`/`--new-baud` take nothing else. PWM boards have
no ids (a servo is its channel): `poda setup --board pca9685|maestro` (cli/_setup_boards.py). Each
ping at a baud nothing answers costs two reply windows (~68 ms with the default USB latency timer;
`--latency-timer-ms 1` with an adapter set to 1 ms); narrow `--ids` to go faster.
"""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING

from ..bridge.rig import PROTOCOL_ALIASES
from ..drivers.base import BusFault
from ..drivers.models import ServoModel
from ..errors import PodaError
from . import _setup_boards
from ._ask import confirm
from ._flags import integer
from ._servo_bus import PROTOCOLS, Found, bauds_for, bus, find_everywhere, max_id, models_of, read_right, sdk_of
from ._setup_boards import BOARDS
from .scan import parse_ids

if TYPE_CHECKING:  # the drivers load termios: only when a bus opens
    from ..drivers.lx16a import Lx16aDriver
    from ..drivers.sdkbus import SdkDriver


#: --blink: LED on and off this many times, each half-period this long
BLINKS, BLINK_HALF_S = 5, 0.2


def register(sub) -> None:
    p = sub.add_parser("setup", help="find servos at every baud; change a servo's id and baud; blink its LED",
                       description=__doc__)
    p.add_argument("--port", required=True, help="serial port (/dev/ttyUSB0, /dev/pts/N)")
    p.add_argument("--protocol", choices=sorted(PROTOCOL_ALIASES), help="default: every protocol (listing)")
    p.add_argument("--ids", help="ids to ping when listing: '1-12', '1,3' (default: every id of the protocol)")
    p.add_argument("--id", type=integer(0, 253), dest="old_id", metavar="OLD", help="the servo to change")
    p.add_argument("--new-id", type=integer(0, 253), metavar="N", help="its new id")
    p.add_argument("--new-baud", type=integer(1, 16_000_000), metavar="B", help="its new baud")
    p.add_argument("--baud", type=integer(1, 16_000_000),
                   help="the servo's present baud (default: find it); when listing, only this baud")
    p.add_argument("--blink", type=integer(0, 253), metavar="ID", help="flash this servo's LED")
    p.add_argument("--yes", action="store_true", help="change without asking")
    p.add_argument("--board", choices=BOARDS,
                   help="a board of hobby PWM servos: list what answers (no ids to set: a servo is its channel)")
    p.add_argument("--latency-timer-ms", type=integer(1, 255), default=16,
                   help="the USB adapter's latency timer the reply windows allow for (default 16)")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.board:
        return _setup_boards.run(args)
    protocol = PROTOCOL_ALIASES[args.protocol] if args.protocol else None
    if args.old_id is None and (args.new_id is not None or args.new_baud is not None):
        raise PodaError("--new-id/--new-baud: say which servo to change with --id")
    if args.old_id is not None and args.blink is not None:
        raise PodaError("--blink: blink a servo or change one, not both at once")
    if args.old_id is not None or args.blink is not None:
        if protocol is None:
            raise PodaError("--protocol: say which protocol the servo speaks (2, 1, sts or scs)")
        check_flags(args, protocol)
        return change(args, protocol) if args.old_id is not None else blink(args, protocol)
    ids = parse_ids(args.ids, max_id(protocol) if protocol else 253) if args.ids else None
    protocols = [protocol] if protocol else list(PROTOCOLS)
    if args.baud is not None:  # that baud only, on the protocols that can run at it
        protocols = [p for p in protocols if args.baud in bauds_for(p)]
        if not protocols:
            raise PodaError(f"--baud {args.baud}: no servo poda can reach runs at it")
    found = read_right([f for p in protocols for f in find_everywhere(
        args.port, [p], ids, [args.baud] if args.baud else None, args.latency_timer_ms)])
    for f in found:
        print(f.line())
    print(f"{len(found)} servo(s) on {args.port}", file=sys.stderr)
    return 0 if found else 1


def check_flags(args, protocol: str) -> None:
    """The ids and bauds the protocol (and its SDK) cannot take: one line naming the flag."""
    top = max_id(protocol)
    for flag, sid in (("--id", args.old_id), ("--new-id", args.new_id), ("--blink", args.blink)):
        if sid is not None and sid > top:
            raise PodaError(f"{flag} {sid}: protocol {protocol} ids run 0..{top}")
    bauds = bauds_for(protocol)
    listed = f"(bauds: {', '.join(str(b) for b in sorted(bauds))})"
    for flag, baud in (("--baud", args.baud), ("--new-baud", args.new_baud)):
        if baud is None or baud in bauds:
            continue
        if len(bauds) == 1:  # the LX-16A: no baud setting in its protocol
            raise PodaError(f"{flag} {baud}: protocol {protocol} servos talk at {bauds[0]} baud only "
                            "(their baud is fixed: the protocol has no command to change it)")
        able = [m.name for m in models_of(protocol) if baud in m.bauds]
        if able:  # the servo can, the SDK cannot (e.g. 76 800 is not in scservo_sdk's list)
            raise PodaError(f"{flag} {baud}: the {'/'.join(able)} can run at it, but {sdk_of(protocol)} cannot "
                            f"open a port at {baud} baud, so poda could not reach the servo there {listed}")
        raise PodaError(f"{flag} {baud}: no protocol {protocol} servo poda can reach runs at it {listed}")


def locate(args, protocol: str, sid: int, flag: str) -> Found:
    """The one servo at `sid` (at --baud, or at whichever baud it answers); PodaError when none, or
    more than one, answers."""
    found = find_everywhere(args.port, [protocol], [sid], [args.baud] if args.baud else None, args.latency_timer_ms)
    where = f"at {args.baud} baud" if args.baud else "at any baud"
    if not found:
        raise PodaError(f"{flag} {sid}: no protocol {protocol} servo answers at id {sid} {where} on {args.port}")
    collided = [f for f in found if f.collided]
    if collided:
        raise PodaError(f"{flag} {sid}: more than one servo answers at id {sid} ({collided[0].baud} baud: their "
                        "replies collide): connect only the servo to change")
    if len(found) > 1:
        raise PodaError(f"{flag} {sid}: servos at id {sid} answer at " + " and ".join(str(f.baud) for f in found)
                        + " baud: say which with --baud")
    if found[0].model is None:
        raise PodaError(f"{flag} {sid}: {found[0].info.model} is not a model poda knows the registers of")
    return found[0]


def change(args, protocol: str) -> int:
    old = locate(args, protocol, args.old_id, "--id")
    m = old.model
    assert m is not None
    new_id = args.old_id if args.new_id is None else args.new_id
    new_baud = old.baud if args.new_baud is None else args.new_baud
    if new_id > m.max_id:
        raise PodaError(f"--new-id {new_id}: the {m.name} takes ids 0..{m.max_id}")
    if why := m.baud_problem(new_baud):
        raise PodaError(f"--new-baud {new_baud}: {why}")
    if (new_id, new_baud) == (args.old_id, old.baud):
        raise PodaError("--new-id/--new-baud: nothing to change (give a new id or a new baud)")
    if new_id != args.old_id:
        for baud in dict.fromkeys((old.baud, new_baud)):
            taken = find_everywhere(args.port, [protocol], [new_id], [baud], args.latency_timer_ms)
            if taken:
                raise PodaError(f"--new-id {new_id}: id {new_id} is taken (a servo answers at it at {baud} baud): "
                                "choose a free id")
    what = f"servo {args.old_id} ({m.name}, {old.baud} baud) to id {new_id}, {new_baud} baud"
    if not args.yes and not confirm(f"Change {what}?", "pass --yes to change without asking"):
        print("nothing changed", file=sys.stderr)
        return 1
    try:
        write_id_and_baud(args, protocol, m, old.baud, new_id, new_baud)
    except BusFault as f:
        raise PodaError(f"{f}: servo {args.old_id} may be half changed (id {args.old_id} or {new_id}, "
                        f"{old.baud} or {new_baud} baud): list the bus with poda setup --port {args.port} "
                        f"--protocol {args.protocol}") from None
    again = find_everywhere(args.port, [protocol], [new_id], [new_baud], args.latency_timer_ms)
    if len(again) != 1 or again[0].collided:
        raise PodaError(f"servo {args.old_id} was written but does not answer at id {new_id}, {new_baud} baud: "
                        f"list the bus with poda setup --port {args.port} --protocol {args.protocol}")
    print(again[0].line())
    print(f"changed {what}; to undo: poda setup --port {args.port} --protocol {args.protocol} --id {new_id} "
          f"--baud {new_baud} --new-id {args.old_id} --new-baud {old.baud}", file=sys.stderr)
    return 0


def write_id_and_baud(args, protocol: str, m: ServoModel, baud: int, new_id: int, new_baud: int) -> None:
    """Torque off, Lock off (Feetech), ID, Baud Rate; Lock on again at the new id and baud. A command
    protocol (LX-16A: no registers, one baud): unload, then its ID command."""
    from ..drivers.lx16a import Lx16aDriver
    from ..drivers.sdkbus import SdkDriver
    sid = args.old_id
    if m.id_reg is None:
        with bus(args.port, protocol, baud, args.latency_timer_ms) as lx:
            assert isinstance(lx, Lx16aDriver)
            lx.change_id(sid, new_id)
        return
    assert m.baud_rate is not None and m.torque_enable is not None
    with bus(args.port, protocol, baud, args.latency_timer_ms) as drv:
        assert isinstance(drv, SdkDriver)
        drv.write_register(sid, m.torque_enable, 0)
        if m.lock is not None:
            drv.write_register(sid, m.lock, 0)
        if new_id != sid:
            answered(drv.write_register, sid, m.id_reg, new_id)
            sid = new_id
        if new_baud != baud:
            answered(drv.write_register, sid, m.baud_rate, m.baud_code(new_baud))
    if m.lock is not None:
        with bus(args.port, protocol, new_baud, args.latency_timer_ms) as drv:
            assert isinstance(drv, SdkDriver)
            drv.write_register(sid, m.lock, 1)


def answered(write, *args) -> None:
    """An ID or Baud Rate write whose status may not come back as asked (a firmware that answers from
    its new id, or at its new baud, which the SDK does not take for the answer): a timeout is let
    pass, and the servo is looked for where it should now be."""
    try:
        write(*args)
    except BusFault as f:
        if f.kind != "timeout":
            raise


def blink(args, protocol: str) -> int:
    found = locate(args, protocol, args.blink, "--blink")
    m = found.model
    assert m is not None
    if m.led is None and m.protocol != "lx16a":
        raise PodaError(f"--blink {args.blink}: the {m.name} has no LED the host can switch")
    print(found.line())
    with bus(args.port, protocol, found.baud, args.latency_timer_ms) as drv:
        led = LedOf(drv, m, args.blink)
        was_on = led.is_on()
        try:
            for _ in range(BLINKS):
                for on in (not was_on, was_on):
                    led.set(on)
                    time.sleep(BLINK_HALF_S)
        finally:
            led.set(was_on)
    return 0


class LedOf:
    """One servo's LED: the LED register (Dynamixel: 1 on) or the LX-16A's LED commands."""

    def __init__(self, drv: SdkDriver | Lx16aDriver, m: ServoModel, sid: int):
        from ..drivers.lx16a import Lx16aDriver
        self.lx = drv if isinstance(drv, Lx16aDriver) else None
        self.regs = None if self.lx is not None else drv
        self.reg, self.sid = m.led, sid

    def is_on(self) -> bool:
        if self.lx is not None:
            return self.lx.led_is_on(self.sid)
        assert self.regs is not None and self.reg is not None
        return bool(self.regs.read_register(self.sid, self.reg))

    def set(self, on: bool) -> None:
        if self.lx is not None:
            self.lx.led(self.sid, on)
        else:
            assert self.regs is not None and self.reg is not None
            self.regs.write_register(self.sid, self.reg, int(on))
