"""`poda studio FIGURE`: the studio — a web page with the figure walking live in 3D and the panels that
steer it (docs/studio.md): drive (speed, turn, gaits, postures, Start, Stop), gait timing (period,
duty), the editors (gait phases, dynamics, path presets) with Save, and an E-STOP always in view. With a
rig (`--rig RIG --port P|emulated`) the servos follow, as under `poda drive`: the same frame source,
the same checks, the same shutdown.

The page is served at http://127.0.0.1:8080 (printed at start; `--http HOST:PORT` to change it, port
0 for any free one); beyond localhost only to a browser bringing the token printed in the address.
Every control becomes a live command through the inbox, as `poda drive`'s inputs do; a refused one
shows its line in the page and changes nothing. Ctrl-C: a controlled stop; a second
Ctrl-C or SIGTERM: torque off at once, the run ends. E-STOP: torque off at once, the page and the bus
kept; Arm starts again (the start pre-flight, the soft start). With a rig: the servo panel; Physics:
the physics preview of the present settings (cli/_session.py). Exit status as poda drive's (4 when
--seconds ran out disarmed, after an E-STOP)."""

from __future__ import annotations

import ipaddress
import signal

from ..bridge.shutdown import Interrupted, Signals, exit_code
from ..errors import PodaError
from ._session import session
from .drive import add_drive_flags

DEFAULT_HTTP = ("127.0.0.1", 8080)


def register(sub) -> None:
    p = sub.add_parser("studio", help="a web page: the figure walking live in 3D, steered from panels",
                       description=__doc__)
    add_drive_flags(p)
    p.add_argument("--http", metavar="HOST:PORT", type=http_address, default=DEFAULT_HTTP,
                   help="where the page is served (default 127.0.0.1:8080: this machine only; another host, e.g. "
                        "0.0.0.0:8080, asks for the token printed at start)")
    p.set_defaults(func=run)


def http_address(text: str) -> tuple[str, int]:
    """(host, port) of `HOST:PORT` or `PORT` (the host 127.0.0.1); the host an IP address (0.0.0.0: every
    interface) or localhost. Beyond a loopback host the page asks for a token (`needs_token`)."""
    host, sep, port_text = text.rpartition(":")
    host = host.strip("[]") if sep else DEFAULT_HTTP[0]
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise PodaError(f"--http {text}: {port_text!r} is not a TCP port (0..65535; 0: any free one)")
    if host != "localhost":
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise PodaError(f"--http {text}: {host!r} is not an IP address (0.0.0.0: every interface; "
                            "127.0.0.1: this machine only)") from None
    return host, int(port_text)


def needs_token(host: str) -> bool:
    """Whether a page served on `host` asks for a token: any host but a loopback one (127.0.0.1, ::1,
    localhost), since anyone who reaches the page could steer the puppet."""
    return not (host == "localhost" or ipaddress.ip_address(host).is_loopback)


def run(args) -> int:
    try:
        from ..studio import document  # noqa: F401  (its tomlkit, asked for here: one line if missing)
        from ..studio.server import Studio
        from ..studio.token import new_token
    except ImportError as e:
        raise PodaError(f"poda studio needs viser ({e.name} is missing): pip install 'poda_hw[studio]'") from None
    with Signals(requests=(signal.SIGINT,)) as signals:
        try:
            return session(args, signals, Studio, token=new_token() if needs_token(args.http[0]) else None)
        except Interrupted as e:
            return exit_code(e.signum)
