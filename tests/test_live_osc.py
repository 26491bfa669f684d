"""The OSC input on a real UDP socket: a python-osc client's scripted session arrives as commands in
order; malformed messages and garbage datagrams (scripted, and fuzzed with hypothesis) are counted,
never reach the inbox, and the server still answers a ping after them."""

import math
import socket
import time

import pytest

pytest.importorskip("pythonosc", reason="pythonosc not installed: pip install 'poda_hw[live]'")

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder  # noqa: E402
from pythonosc.osc_message import OscMessage  # noqa: E402
from pythonosc.osc_message_builder import OscMessageBuilder  # noqa: E402
from pythonosc.udp_client import SimpleUDPClient  # noqa: E402

from poda_hw.errors import PodaError  # noqa: E402
from poda_hw.live.commands import Command  # noqa: E402
from poda_hw.live.inbox import Inbox  # noqa: E402
from poda_hw.live.inputs import open_input  # noqa: E402
from poda_hw.live.inputs.osc import ADDRESSES  # noqa: E402

pytestmark = pytest.mark.live

GAITS = ["walk", "trot"]
POSTURES = ["stand", "sit", "rest"]


@pytest.fixture(scope="module")
def server():
    """(inbox, input, client) of an OSC input on a free loopback port; each test empties the inbox."""
    box = Inbox()
    inp = open_input("osc:127.0.0.1:0", box, GAITS, POSTURES)
    inp.start()
    client = SimpleUDPClient(*inp.address)
    yield box, inp, client
    inp.close()
    client._sock.close()


def ping(client) -> tuple[int, int]:
    """Ping the server and wait for its pong: (commands received, messages rejected) so far."""
    client.send_message("/poda/ping", [])
    m = OscMessage(client.receive(timeout=5.0))
    assert m.address == "/poda/pong"
    return tuple(m.params)


def message(address: str, *args: tuple) -> bytes:
    """A message of (value, OSC type tag) arguments."""
    b = OscMessageBuilder(address)
    for value, tag in args:
        b.add_arg(value, tag)
    return b.build().dgram


def bundle(*dgrams: bytes) -> bytes:
    b = OscBundleBuilder(IMMEDIATELY)
    for d in dgrams:
        b.add_content(OscMessage(d))
    return b.build().dgram


def send_raw(inp, datagrams) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for d in datagrams:
            s.sendto(d, inp.address)


def test_a_scripted_session_arrives_as_commands_in_order(server):
    box, inp, client = server
    box.take()
    script = [("/poda/start", []), ("/poda/speed", [0.05]), ("/poda/turn", [20]), ("/poda/gait", ["trot"]),
              ("/poda/posture", ["sit"]), ("/poda/posture", ["stand", 1.5]), ("/poda/period", [1.2]),
              ("/poda/path", ["circle:1"]), ("/poda/look", [1.0, 2.0, 0.3]), ("/poda/look", []),
              ("/poda/stop", []), ("/poda/estop", [])]
    for address, args in script:
        client.send_message(address, args)
    ping(client)
    got = box.take()
    assert [str(a.command) for a in got] == ["start", "speed 0.05", "turn 20", "gait trot", "posture sit",
                                             "posture stand 1.5", "period 1.2", "path circle:1", "look 1 2 0.3",
                                             "look", "stop", "estop"]
    assert {a.source for a in got} == {"osc"}
    assert got[1].command.args[0] == pytest.approx(0.05, abs=1e-7)      # a float32 on the wire


MALFORMED = [
    message("/poda/speed", ("fast", "s")), message("/poda/speed", (math.nan, "f")),
    message("/poda/speed", (math.inf, "d")), message("/poda/speed", (1e300, "d")),
    message("/poda/speed", (-1.0, "f")), message("/poda/speed", (1.0, "f"), (2.0, "f")), message("/poda/speed"),
    message("/poda/speed", (2 ** 62, "h")), message("/poda/turn", (True, "T")), message("/poda/turn", (None, "N")),
    message("/poda/gait", (3, "i")), message("/poda/gait", ("gallop", "s")), message("/poda/posture", ("fly", "s")),
    message("/poda/posture", ("sit", "s"), ("slow", "s")), message("/poda/posture", ("sit", "s"), (-1.0, "f")),
    message("/poda/fly"), message("/other/speed", (0.1, "f")), message("/poda/*", (0.1, "f")),
    message("/poda/start", (1.0, "f")), message("/poda/estop", (1, "i")), message("/poda/look", (1.0, "f"), (2.0, "f")),
    message("/poda/look", ("a", "s"), ("b", "s"), ("c", "s")), message("/poda/path", ("", "s")),
    message("/poda/gait", (b"walk", "b")), message("/poda/ping", (1, "i")),
    b"", b"\x00\x01\x02", b"/poda/speed\x00", b"#bundle\x00\x00\x00", b"#bundle\x00" + b"\xff" * 20,
    b"/poda/speed\x00,f\x00\x00\x00", b"/poda/stop\x00\x00,x\x00\x00",
    b"/poda/speed\x00,[f]\x00\x00\x00\x00" + message("/x", (0.1, "f"))[-4:], bytes(range(256)),
]


def nested(depth: int) -> bytes:
    """A bundle holding a bundle ... `depth` deep, a valid /poda/stop at the bottom."""
    d = message("/poda/stop")
    for _ in range(depth):
        d = b"#bundle\x00" + bytes(7) + b"\x01" + len(d).to_bytes(4, "big") + d
    return d


MALFORMED += [nested(20), bundle(message("/poda/stop"))[:-4], bundle(message("/poda/stop"))[:-8] + b"\x00\x00\x00\x07",
              b"#bundle\x00\x00\x00\x00\x00\x00\x00\x00\x01\xff\xff\xff\xff/poda/stop\x00\x00"]


def test_malformed_messages_are_counted_and_never_reach_the_inbox(server, caplog):
    box, inp, client = server
    box.take()
    before = box.rejected_counts["osc"]
    send_raw(inp, MALFORMED)
    received, _ = ping(client)
    assert box.take() == []
    assert box.rejected_counts["osc"] - before == len(MALFORMED)
    assert client.send_message("/poda/speed", [0.02]) is None and ping(client)[0] == received + 1
    assert [str(a.command) for a in box.take()] == ["speed 0.02"]
    assert {r.name for r in caplog.records} == {"poda_hw.live.inputs"}     # its rate-limited log only


def test_bundles_nest_a_few_deep(server):
    box, inp, client = server
    box.take()
    send_raw(inp, [nested(3)])
    ping(client)
    assert [str(a.command) for a in box.take()] == ["stop"]


def test_a_bundle_is_taken_message_by_message(server):
    box, inp, client = server
    box.take()
    before = box.rejected_counts["osc"]
    send_raw(inp, [bundle(message("/poda/speed", (math.nan, "f")), message("/poda/gait", ("walk", "s")),
                          message("/poda/nope"), message("/poda/stop"))])
    ping(client)
    assert [str(a.command) for a in box.take()] == ["gait walk", "stop"]
    assert box.rejected_counts["osc"] - before == 2


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.binary(max_size=300), min_size=1, max_size=20))
def test_garbage_datagrams_never_become_commands_nor_stop_the_server(server, datagrams):
    box, inp, client = server
    box.take()
    before = box.rejected_counts["osc"]
    send_raw(inp, datagrams)
    ping(client)
    assert box.take() == []
    assert box.rejected_counts["osc"] - before >= len(datagrams)


ARGS = st.one_of(st.tuples(st.floats(allow_nan=True, allow_infinity=True, width=32), st.just("f")),
                 st.tuples(st.floats(allow_nan=True, allow_infinity=True), st.just("d")),
                 st.tuples(st.integers(-2 ** 31, 2 ** 31 - 1), st.just("i")),
                 st.tuples(st.integers(-2 ** 63, 2 ** 63 - 1), st.just("h")),
                 st.tuples(st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=80),
                           st.just("s")),
                 st.tuples(st.sampled_from(GAITS + POSTURES), st.just("s")),
                 st.tuples(st.booleans(), st.sampled_from("TF")), st.tuples(st.none(), st.just("N")),
                 st.tuples(st.binary(min_size=1, max_size=16), st.just("b")))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.sampled_from([a for a in ADDRESSES if a != "/poda/ping"] + ["/poda/x"]),
                          st.lists(ARGS, max_size=4)), min_size=1, max_size=10))
def test_fuzzed_messages_become_valid_commands_or_are_counted(server, messages):
    box, inp, client = server
    box.take()
    before = box.rejected_counts["osc"]
    send_raw(inp, [message(address, *args) for address, args in messages])
    ping(client)
    got = box.take()
    assert len(got) + box.rejected_counts["osc"] - before == len(messages)
    for a in got:
        assert Command.from_json(a.command.to_json()) == a.command      # valid: it remakes itself
        assert a.command.kind not in ("gait", "posture") or a.command.args[0] in GAITS + POSTURES


@pytest.mark.parametrize("spec, match", [("osc:abc", "not a UDP port"), ("osc:70000", "not a UDP port"),
                                         ("osc:127.0.0.1:", "not a UDP port"), ("osc::9000", "no host"),
                                         ("osc:no.such.host.invalid:9000", "cannot listen"),
                                         ("joystick", "not an input"), ("keyboard:x", "not an input")])
def test_a_bad_spec_is_one_line(spec, match):
    with pytest.raises(PodaError, match=match) as e:
        open_input(spec, Inbox(), GAITS, POSTURES)
    assert "\n" not in str(e.value)


def test_a_port_in_use_is_refused_and_close_frees_it():
    first = open_input("osc:0", Inbox(), GAITS, POSTURES)
    assert first.address[0] == "127.0.0.1"
    port = first.address[1]
    with pytest.raises(PodaError, match="in use"):
        open_input(f"osc:{port}", Inbox(), GAITS, POSTURES)
    first.start()
    first.close()
    first.close()
    again = open_input(f"osc:{port}", Inbox(), GAITS, POSTURES)
    assert any(f"127.0.0.1:{port}" in line for line in again.help_lines())
    t0 = time.monotonic()
    again.close()                                      # never started: closes too
    assert time.monotonic() - t0 < 1.0


def test_a_datagram_that_fails_in_handling_does_not_end_the_server(monkeypatch):
    box = Inbox()
    with open_input("osc:0", box, GAITS, POSTURES) as inp:
        client = SimpleUDPClient(*inp.address)
        handle = type(inp).message

        def failing(self, address, params, sender):
            if address == "/poda/gait":
                raise RuntimeError("a bug")
            handle(self, address, params, sender)

        monkeypatch.setattr(type(inp), "message", failing)
        client.send_message("/poda/gait", ["walk"])
        client.send_message("/poda/stop", [])
        ping(client)
        assert [str(a.command) for a in box.take()] == ["stop"]
        assert "RuntimeError: a bug" in box.rejected[0][1]
        client._sock.close()
