"""`poda scan --port P [--protocol 2|1|sts|scs|lx16a] [--baud B] [--ids 0-253]`: list the servos on a bus.

One line per servo found: id, model name, firmware, protocol. Without `--protocol` every protocol is
tried in turn (Dynamixel 2.0, 1.0, Feetech STS, SCS) and the summary says which answered; a servo that
answers several (Dynamixel 1.0 and Feetech share one framing) is listed as the model one of them names.
Protocol 2.0 uses one broadcast ping; the others ping id by id (a silent id costs the SDK's ~34 ms
timeout and as long again for a late reply to drain, so narrow `--ids` to go faster). Two servos at one
id garble each other's replies: that id is listed as such. `poda setup` looks at every baud. A port
another process holds is refused with one line naming it. `--port emulated` scans an in-process
emulated bus of `--servos` (default 12 servos ids 1-12 of the protocol's model; XL430-W250 without
`--protocol`).
"""

from __future__ import annotations

import sys

from ..bridge.rig import PROTOCOL_ALIASES
from ..drivers.base import BusSpec
from ..drivers.registry import load_driver
from ..errors import PodaError
from ._flags import integer
from ._servo_bus import PROTOCOLS, driver_for, find_everywhere

#: the model `--port emulated` uses when --servos is not given
DEFAULT_EMULATED = {"2.0": "XL430-W250", "1.0": "AX-12A", "sts": "STS3215", "scs": "SCS0009", "lx16a": "LX-16A"}
#: the baud when --baud is not given: 1 Mbps, but for a protocol fixed at another
DEFAULT_BAUD = {"lx16a": 115_200}


def register(sub) -> None:
    p = sub.add_parser("scan", help="list the servos answering on a serial port", description=__doc__)
    p.add_argument("--port", required=True, help="serial port (/dev/ttyUSB0, /dev/pts/N) or 'emulated'")
    p.add_argument("--protocol", choices=sorted(PROTOCOL_ALIASES),
                   help="default: try every protocol of a register table (Dynamixel 2.0, 1.0, Feetech STS, SCS)")
    p.add_argument("--baud", type=integer(1, 16_000_000), default=None,
                   help="default 1000000 (lx16a: 115200, the only rate it speaks)")
    p.add_argument("--ids", default="0-253", help="ids to ping: '1-12', '1,3,5-7' (default 0-253)")
    p.add_argument("--servos", default=None, metavar="ID[-ID]:MODEL",
                   help="with --port emulated: the emulated servos (default 1-12 of the protocol's model)")
    p.set_defaults(func=run)


def parse_ids(text: str, top: int = 253) -> list[int]:
    """`'1-12'`, `'1,3,5-7'` → sorted ids, each 0..`top`."""
    ids: list[int] = []
    for item in text.split(","):
        lo, dash, hi = item.strip().partition("-")
        try:
            first, last = int(lo), int(hi if dash else lo)
        except ValueError:
            raise PodaError(f"--ids: {item!r}: expected ID or ID-ID, e.g. 1-12") from None
        if not 0 <= first <= last <= top:
            raise PodaError(f"--ids: {item!r}: ids run 0..{top}")
        ids.extend(range(first, last + 1))
    return sorted(set(ids))


def run(args) -> int:
    protocols = [PROTOCOL_ALIASES[args.protocol]] if args.protocol else list(PROTOCOLS)
    if protocols[0] not in PROTOCOLS:      # a command protocol (LX-16A): its driver's own scan
        return _scan_with_driver(args, protocols[0])
    args.baud = args.baud or 1_000_000
    ids = parse_ids(args.ids)
    serial_factory = None
    if args.port == "emulated":
        from ..sim.bus import EmulatedBus, parse_servos
        from ..sim.servo_tables import MODELS
        servos = parse_servos([args.servos or f"1-12:{DEFAULT_EMULATED[protocols[0]]}"])
        first = MODELS.get(next(iter(servos.values())))
        emulated = protocols[0] if args.protocol or first is None else first.protocol
        serial_factory = EmulatedBus(emulated, servos, instant=True, baud=args.baud).serial
    elif args.servos:
        raise PodaError("--servos is only for --port emulated")
    tried = [p for p in protocols if args.baud in (load_driver(driver_for(p)).bauds or ())]
    if not tried:
        raise PodaError(f"--baud {args.baud}: not a baud the SDK of protocol {', '.join(protocols)} can open")
    found = find_everywhere(args.port, tried, ids, [args.baud], serial_factory=serial_factory)
    for f in found:
        print(f.line() if f.collided else
              f"{f.info.id:>3}  {f.info.model:<12} firmware {f.info.firmware:<4} protocol {f.protocol}")
    answered = list(dict.fromkeys(f.protocol for f in found))
    what = f"protocol {', '.join(answered)} answered" if answered else f"no answer to protocol {', '.join(tried)}"
    if len(tried) < len(protocols):
        what += f" ({', '.join(p for p in protocols if p not in tried)}: its SDK cannot open {args.baud} baud)"
    print(f"{len(found)} servo(s) on {args.port} at {args.baud} baud: {what}"
          + ("" if found else "; poda setup looks at every baud"), file=sys.stderr)
    return 0 if found else 1


def _scan_with_driver(args, protocol: str) -> int:
    """`poda scan` of a protocol with no register table (LX-16A): its driver's scan, at its one baud."""
    name = driver_for(protocol)
    ids = parse_ids(args.ids, load_driver(name).max_id)
    baud = args.baud or DEFAULT_BAUD.get(protocol, 1_000_000)
    serial_factory = None
    if args.port == "emulated":
        from ..sim.bus import EmulatedBus, parse_servos
        servos = parse_servos([args.servos or f"1-12:{DEFAULT_EMULATED[protocol]}"])
        serial_factory = EmulatedBus(protocol, servos, instant=True, baud=baud).serial
    elif args.servos:
        raise PodaError("--servos is only for --port emulated")
    drv = load_driver(name)(BusSpec("scan", name, args.port, baud, protocol), serial_factory=serial_factory)
    drv.open()
    try:
        found = drv.scan(ids)
    finally:
        drv.close()
    for info in found:
        print(f"{info.id:>3}  {info.model:<12} firmware {info.firmware:<4} protocol {protocol}")
    print(f"{len(found)} servo(s) on {args.port} at {baud} baud: "
          + (f"protocol {protocol} answered" if found else f"no answer to protocol {protocol}"), file=sys.stderr)
    return 0 if found else 1
