"""Hostile clients: a poison message, a burst of 10,000 messages or a malformed HTTP request
costs the other clients nothing, changes nothing, and is answered (an error reply, a 4xx).

Every test here runs on loopback, bounds its waits and stops by itself.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import json
import re
import socket
import sys
import time

import aiohttp
import pytest
import yarl
from conftest import small_viewer
from test_flow import next_of, run_async, ws_url

from lfdvr.viewer.hub import MESSAGE_BURST, MESSAGES_PER_SECOND, Inbox
from lfdvr.viewer.protocol import MAX_TF_POINTS, MessageError, parse_message, unpack_frame

# (name, message, what the error reply says)
POISON = [
    ("degenerate range", '{"type": "tf", "range": [0, 1e-300]}', "too narrow"),
    ("float32-equal range", '{"type": "tf", "range": [1, 1.00000001]}', "too narrow"),
    ("5000-digit step", '{"type": "seek", "step": ' + "9" * 5000 + "}", "5000 digits"),
    ("5000-digit azimuth", '{"type": "camera", "azimuth": 1' + "0" * 4999 + "}", "5000 digits"),
    ("5000-digit ack", '{"type": "ack", "frame": -' + "9" * 5000 + "}", "5000 digits"),
    ("5000-digit range", '{"type": "tf", "range": [0, ' + "7" * 5000 + "]}", "5000 digits"),
    ("overflowing float", '{"type": "camera", "zoom": 1e999}', "finite number"),
    ("Infinity", '{"type": "camera", "zoom": Infinity}', "finite number"),
    ("-Infinity in a range", '{"type": "tf", "range": [-Infinity, 1]}', "finite number"),
    ("NaN fps", '{"type": "fps", "fps": NaN}', "finite number"),
    ("NaN opacity", '{"type": "tf", "points": [[0, NaN], [1, 1]]}', "finite number"),
    (
        "too many points",
        json.dumps({"type": "tf", "points": [[k / 100, 0.5] for k in range(MAX_TF_POINTS + 1)]}),
        "list of 2 to",
    ),
    ("nested value", '{"type": "camera", "zoom": [[[[1]]]]}', "finite number"),
    ("deep nesting", "[" * 3000 + "]" * 3000, "not valid JSON"),
    ("lone surrogate preset", '{"type": "tf", "preset": "\\ud800"}', "unknown preset"),
    ("null type", '{"type": null}', "unknown message type"),
    ("object type", '{"type": {"type": "play"}}', "unknown message type"),
    ("huge delta", '{"type": "step", "delta": 100000000000}', "must lie in"),
    ("huge seek", '{"type": "seek", "step": 4294967296}', "must lie in"),
]


@pytest.mark.parametrize("text, reason", [p[1:] for p in POISON], ids=[p[0] for p in POISON])
def test_poison_messages_are_refused_by_the_parser_or_the_server(text, reason):
    """Most are refused while parsing; an unknown preset only by the server (see below)."""
    if reason == "unknown preset":
        assert parse_message(text)["preset"] == "\ud800"
        return
    with pytest.raises(MessageError, match=reason):
        parse_message(text)


def test_integers_are_bounded_before_conversion():
    # Python refuses int() of more than 4300 digits with a ValueError of its own; the
    # parser refuses long integers itself, before converting them, whatever their length.
    for digits in (41, 4300, 4301, 5000, 15000):
        with pytest.raises(MessageError, match=f"{digits} digits"):
            parse_message('{"type": "ack", "frame": ' + "1" * digits + "}")
    assert parse_message('{"type": "ack", "frame": 9007199254740992}')["frame"] == 2**53


@pytest.fixture(scope="module")
def playing():
    """A viewer that renders continuously (so frames flow while a client misbehaves)."""
    handle = small_viewer(playing=True)
    yield handle
    handle.close()


def steering(state: dict) -> dict:
    """What a client steers in a state message (the step moves on by itself while playing)."""
    return {k: state[k] for k in ("camera", "tf", "fps", "playing")}


def on_loop(server, fn, *args):
    """fn(*args) on the server's event loop; its result or its exception."""

    async def call():
        return fn(*args)

    return asyncio.run_coroutine_threadsafe(call(), server._loop).result(timeout=10)


class FrameClock:
    """A client that reads and acknowledges every frame and notes when each arrived."""

    def __init__(self, session, url):
        self.session, self.url = session, url
        self.times: list[float] = []
        self.stop = asyncio.Event()
        self.closed = None

    async def run(self):
        async with self.session.ws_connect(self.url) as ws:
            while not self.stop.is_set():
                try:
                    msg = await ws.receive(timeout=0.2)
                except asyncio.TimeoutError:
                    continue
                if msg.type == aiohttp.WSMsgType.BINARY:
                    self.times.append(time.monotonic())
                    header, _ = unpack_frame(msg.data)
                    await ws.send_str(json.dumps({"type": "ack", "frame": header["frame"]}))
                elif msg.type != aiohttp.WSMsgType.TEXT:
                    self.closed = msg.type
                    return

    def first_after(self, t: float):
        return next((x for x in self.times if x >= t), None)

    def max_gap(self, t0: float, t1: float) -> float:
        """The longest time in [t0, t1] without a frame."""
        marks = [t0] + [x for x in self.times if t0 < x < t1] + [t1]
        return max(b - a for a, b in zip(marks, marks[1:]))


async def wait_for(condition, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {timeout} s: {what}")
        await asyncio.sleep(0.02)


def test_poison_messages_change_nothing_and_cost_others_nothing(playing):
    """Each poison message: an error reply to its sender, whose socket stays open; the
    state as it was; a client already connected gets a frame within 1 s; a client that
    connects afterwards gets its info and a frame (the 1e-300 range used to close every
    later connection at once)."""
    server = playing.server
    url = ws_url(playing)

    async def run():
        async with aiohttp.ClientSession() as session:
            clock = FrameClock(session, url)
            watcher = asyncio.create_task(clock.run())
            await wait_for(lambda: clock.times, 30, "a first frame")
            async with session.ws_connect(url) as ws:
                await next_of(ws, "info")
                before = steering(on_loop(server, server.state))
                replies, late = {}, []
                for name, text, _ in POISON:
                    t = time.monotonic()
                    await ws.send_str(text)
                    replies[name] = await next_of(ws, "error", timeout=10)
                    await wait_for(lambda t=t: clock.first_after(t), 10, f"a frame after {name}")
                    late.append((name, clock.first_after(t) - t))
                    assert not ws.closed, name
                after = steering(on_loop(server, server.state))
                # The sender is still served: a valid change is applied and announced.
                await ws.send_str('{"type": "camera", "azimuth": 33, "interacting": false}')
                while (await next_of(ws, "state", timeout=10))["camera"]["azimuth"] != 33:
                    pass
                # A newcomer is served as if nothing happened.
                async with session.ws_connect(url) as fresh:
                    info = await next_of(fresh, "info", timeout=10)
                    t = time.monotonic()
                    while True:
                        msg = await fresh.receive(timeout=10)
                        if msg.type == aiohttp.WSMsgType.BINARY:
                            break
                        assert msg.type == aiohttp.WSMsgType.TEXT, msg.type
                    newcomer = time.monotonic() - t
            clock.stop.set()
            await watcher
            return replies, late, before, after, info, newcomer, clock.closed

    replies, late, before, after, info, newcomer, closed = run_async(run())
    for name, _, reason in POISON:
        assert reason in replies[name]["message"], (name, replies[name])
    assert before == after
    assert info["tf"]["range"] == before["tf"]["range"]
    slow = [(name, round(dt, 3)) for name, dt in late if dt >= 1.0]
    assert not slow, f"the other client waited 1 s or more for a frame after {slow}"
    assert newcomer < 1.0, newcomer
    assert closed is None


def test_a_change_the_renderer_would_refuse_is_refused_and_nothing_changes(playing):
    """The semantic check itself, below the parser: a TF range the kernels cannot use
    and an unknown preset are refused by building what they would produce."""
    server = playing.server
    before = steering(on_loop(server, server.state))
    for kind, change, reason in [
        ("tf", {"range": (0.0, 1e-300)}, "float32"),
        ("tf", {"range": (float("nan"), 1.0)}, "finite"),
        ("tf", {"preset": "\ud800"}, "unknown preset"),
        ("tf", {"points": [(0.0, 0.0), (1.0, 2.0)]}, "[0, 1]"),
        ("camera", {"zoom": float("inf")}, "refused"),
    ]:
        with pytest.raises(MessageError, match=re.escape(reason)):
            on_loop(server, server.apply, kind, change)
        assert steering(on_loop(server, server.state)) == before, (kind, change)
        assert on_loop(server, server.info)["type"] == "info"


BURSTER = r"""
import asyncio, json, sys, time
import aiohttp

async def main(url, n):
    async with aiohttp.ClientSession() as session:
        async with session.ws_connect(url) as ws:
            async def until(test):
                while True:
                    msg = await ws.receive(timeout=120)
                    if msg.type == aiohttp.WSMsgType.BINARY:  # acknowledged: stays welcome
                        size = int.from_bytes(msg.data[4:8], "little")
                        head = json.loads(msg.data[8 : 8 + size])
                        await ws.send_str(json.dumps({"type": "ack", "frame": head["frame"]}))
                    elif msg.type == aiohttp.WSMsgType.TEXT:
                        data = json.loads(msg.data)
                        if test(data):
                            return data
                    else:
                        raise SystemExit(f"connection ended: {msg.type}")

            await until(lambda m: m["type"] == "info")
            t0 = time.monotonic()
            for k in range(n - 1):
                msg = {"type": "camera", "azimuth": k % 360, "interacting": True}
                await ws.send_str(json.dumps(msg))
            await ws.send_str('{"type": "camera", "azimuth": 123.25, "interacting": false}')
            sent = time.monotonic() - t0
            await until(lambda m: m["type"] == "state" and m["camera"]["azimuth"] == 123.25)
            drained = time.monotonic() - t0
            for kind, playing in (("pause", False), ("play", True)):
                await ws.send_str(json.dumps({"type": kind}))
                await until(lambda m: m["type"] == "state" and m["playing"] is playing)
            print(json.dumps({"sent": sent, "drained": drained}))

asyncio.run(main(sys.argv[1], int(sys.argv[2])))
"""


def test_a_burst_of_10000_messages_costs_another_client_nothing(playing):
    """10,000 camera messages as fast as a client (its own process) can send them: another
    client never waits 1 s for a frame, the burst is coalesced (latest wins) and read at
    the client's rate, its sender stays connected, and its last message is what the
    state shows."""
    server = playing.server
    url = ws_url(playing)
    n = 10_000

    async def run():
        async with aiohttp.ClientSession() as session:
            clock = FrameClock(session, url)
            watcher = asyncio.create_task(clock.run())
            await wait_for(lambda: clock.times, 30, "a first frame")
            merged0, received0 = server.coalesced, server.received
            burster = await asyncio.create_subprocess_exec(
                sys.executable, "-c", BURSTER, url, str(n), stdout=asyncio.subprocess.PIPE
            )
            try:
                await wait_for(lambda: server.received > received0, 60, "the burst to start")
                t0 = time.monotonic()
                await wait_for(
                    lambda: server.orbit.azimuth == 123.25, 120, "the burst's last message applied"
                )
                t1 = time.monotonic()
                await asyncio.sleep(0.3)  # and frames go on after it
                out, _ = await asyncio.wait_for(burster.communicate(), 60)
            finally:
                if burster.returncode is None:
                    burster.kill()
                    await burster.wait()
            clock.stop.set()
            await watcher
            assert burster.returncode == 0, out
            return (
                clock.max_gap(t0, t1 + 0.3),
                json.loads(out),
                server.coalesced - merged0,
                clock.closed,
            )

    gap, burst, merged, closed = run_async(run())
    assert closed is None
    assert gap < 1.0, f"another client waited {gap:.2f} s for a frame during the burst"
    # Read at the client's rate, not faster: the burst takes (n - burst) / rate at least.
    assert burst["drained"] >= 0.9 * (n - MESSAGE_BURST) / MESSAGES_PER_SECOND, burst
    assert merged > n // 2, f"only {merged} of {n} messages were coalesced"
    print(
        f"burst of {n}: sent in {burst['sent']:.2f} s, applied in {burst['drained']:.2f} s, "
        f"{merged} coalesced, another client's longest wait for a frame {gap:.3f} s"
    )


CROWD = r"""
import asyncio, json, sys, time
import aiohttp

async def member(session, url, k, seconds, counts):
    async with session.ws_connect(url) as ws:
        end, nxt = time.monotonic() + seconds, time.monotonic() + (k % 10) / 20
        while time.monotonic() < end:
            if time.monotonic() >= nxt:  # steering twice a second, each its own azimuth
                await ws.send_str(json.dumps({"type": "camera", "azimuth": k, "interacting": True}))
                nxt += 0.5
            try:
                msg = await ws.receive(timeout=0.1)
            except asyncio.TimeoutError:
                continue
            if msg.type == aiohttp.WSMsgType.BINARY:
                size = int.from_bytes(msg.data[4:8], "little")
                head = json.loads(msg.data[8 : 8 + size])
                await ws.send_str(json.dumps({"type": "ack", "frame": head["frame"]}))
                counts[k] += 1
            elif msg.type != aiohttp.WSMsgType.TEXT:
                return

async def main(url, n, seconds):
    counts = [0] * n
    conn = aiohttp.TCPConnector(limit=0)
    async with aiohttp.ClientSession(connector=conn) as session:
        await asyncio.gather(*(member(session, url, k, seconds, counts) for k in range(n)))
    print(json.dumps({"frames": counts}))

asyncio.run(main(sys.argv[1], int(sys.argv[2]), float(sys.argv[3])))
"""


def test_200_steering_clients_cost_another_client_little(playing):
    """200 clients (their own process) connected, each steering twice a second and
    acknowledging its frames: another client still gets a frame at least every 3 s, and
    the crowd's own clients get frames too."""
    server = playing.server
    url = ws_url(playing)
    n, seconds = 200, 8.0

    async def run():
        async with aiohttp.ClientSession() as session:
            clock = FrameClock(session, url)
            watcher = asyncio.create_task(clock.run())
            await wait_for(lambda: clock.times, 30, "a first frame")
            crowd = await asyncio.create_subprocess_exec(
                sys.executable,
                "-c",
                CROWD,
                url,
                str(n),
                str(seconds),
                stdout=asyncio.subprocess.PIPE,
            )
            try:
                await wait_for(lambda: len(server.hub.clients) > n // 2, 60, "the crowd to join")
                t0 = time.monotonic()
                out, _ = await asyncio.wait_for(crowd.communicate(), 120)
                t1 = time.monotonic()
            finally:
                if crowd.returncode is None:
                    crowd.kill()
                    await crowd.wait()
            clock.stop.set()
            await watcher
            assert crowd.returncode == 0, out
            return clock.max_gap(t0, t1), json.loads(out)["frames"], clock.closed

    gap, frames, closed = run_async(run())
    assert closed is None
    assert gap < 3.0, f"another client waited {gap:.2f} s for a frame among {n} clients"
    assert sum(f > 0 for f in frames) >= 0.9 * n, f"crowd clients without a frame: {frames}"
    print(f"{n} clients: another client's longest wait for a frame {gap:.3f} s")


def test_merged_camera_changes_apply_as_in_turn_and_a_refusal_reaches_its_sender(
    playing, monkeypatch
):
    """Camera changes of several clients in one cycle are one commit whose fields are the
    later ones'; where it is refused, each is tried in turn and only the sender of the
    refused one hears of it."""
    server = playing.server
    real = server.apply

    def apply(kind, change):  # a refusal the parser cannot see: the render would fail
        if kind == "camera" and change.get("zoom") == 9.5:
            raise MessageError("refused, the view would be invalid")
        return real(kind, change)

    monkeypatch.setattr(server, "apply", apply)

    class Client:
        def __init__(self):
            self.said = []

        def say(self, msg):
            self.said.append(msg)

    a, b, c = Client(), Client(), Client()

    async def on_loop(cameras):
        return server._apply_cameras(cameras)

    def run(cameras):
        return asyncio.run_coroutine_threadsafe(on_loop(cameras), server._loop).result(30)

    assert run([(a, "camera", {"azimuth": 10.0, "zoom": 2.0}), (c, "camera", {"zoom": 3.0})])
    assert (server.orbit.azimuth, server.orbit.zoom) == (10.0, 3.0)
    assert a.said == c.said == []
    cameras = [(a, "camera", {"azimuth": 20.0}), (b, "camera", {"zoom": 9.5})]
    cameras.append((c, "camera", {"elevation": 5.0}))
    assert run(cameras)
    assert (server.orbit.azimuth, server.orbit.zoom, server.orbit.elevation) == (20.0, 3.0, 5.0)
    assert a.said == c.said == []
    assert [m["request"] for m in b.said] == ["camera"] and "invalid" in b.said[0]["message"]


def test_a_stalled_half_frame_stalls_nobody(playing):
    """A connection that sends half a WebSocket frame and stops holds nothing up."""
    port = playing.server.port
    url = ws_url(playing)
    raw = socket.create_connection(("127.0.0.1", port), timeout=5)
    try:
        raw.sendall(
            b"GET /ws HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nUpgrade: websocket\r\n"
            b"Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
            b"Sec-WebSocket-Version: 13\r\n\r\n" % port
        )
        assert b" 101 " in raw.recv(4096)
        raw.sendall(b"\x81\xfe\xff\xff\x00\x00\x00\x00" + b"{" * 100)  # 65535 bytes promised

        async def run():
            async with aiohttp.ClientSession() as session:
                clock = FrameClock(session, url)
                watcher = asyncio.create_task(clock.run())
                await wait_for(lambda: clock.times, 30, "a first frame")
                t0 = time.monotonic()
                await asyncio.sleep(1.5)
                clock.stop.set()
                await watcher
                return clock.max_gap(t0, t0 + 1.5)

        assert run_async(run()) < 1.0
    finally:
        raw.close()


def test_the_inbox_merges_by_kind_and_limits_the_read_rate():
    inbox = Inbox(rate=200, burst=20)
    for msg in [
        {"type": "camera", "azimuth": 1.0, "interacting": True},
        {"type": "camera", "zoom": 2.0},
        {"type": "camera", "azimuth": 3.0, "interacting": False},
        {"type": "pause"},
        {"type": "step", "delta": -1},
        {"type": "step", "delta": -1},
        {"type": "tf", "points": [[0, 0], [1, 1]]},
        {"type": "tf", "preset": "bone"},  # a new preset: its own curve
        {"type": "tf", "range": [0, 2]},
    ]:
        inbox.merge(msg, current_preset="fire")
    assert inbox.take() == {
        "camera": {"azimuth": 3.0, "zoom": 2.0, "interacting": False},
        "playback": {"playing": False, "delta": -2, "request": "step"},
        "tf": {"preset": "bone", "range": [0, 2]},
    }
    inbox.merge({"type": "tf", "points": [[0, 0], [1, 1]]}, "fire")
    inbox.merge({"type": "tf", "preset": "fire"}, "fire")  # the same preset keeps the points
    inbox.merge({"type": "seek", "step": 4}, "fire")
    inbox.merge({"type": "step", "delta": 2}, "fire")
    assert inbox.take() == {
        "tf": {"points": [[0, 0], [1, 1]], "preset": "fire"},
        "playback": {"base": 4, "delta": 2, "request": "seek"},
    }
    assert inbox.take() == {}

    async def admit(n):
        t0 = time.monotonic()
        for _ in range(n):
            await inbox.admit()
        return time.monotonic() - t0

    # 20 at once, then 200 a second: 120 messages take at least 0.5 s. (In a thread of its
    # own: a browser test's Playwright keeps an event loop running in this one.)
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        assert pool.submit(asyncio.run, admit(120)).result(timeout=30) >= 0.45


def http_status(url: str, headers=None) -> int:
    async def run():
        async with aiohttp.ClientSession() as session:
            async with session.get(yarl.URL(url, encoded=True), headers=headers or {}) as r:
                return r.status

    return run_async(run())


def test_malformed_requests_are_4xx_never_500():
    handle = small_viewer(host="0.0.0.0")
    try:
        port, token = handle.server.port, handle.server.token
        base = f"http://127.0.0.1:{port}"
        cases = {
            "non-ASCII token": (f"{base}/?token=%C3%A9t%C3%A9", 403),
            "invalid UTF-8 token": (f"{base}/?token=%FF%FE", 403),
            "NUL token": (f"{base}/?token=%00", 403),
            "NUL in a static path": (f"{base}/static/viewer%00.js", 404),
            "NUL before the extension": (f"{base}/static/a%00b.css", 404),
            "non-ASCII static path": (f"{base}/static/%C3%A9.js", 404),
            "invalid UTF-8 static path": (f"{base}/static/%FF.js", 404),
            "dot-dot static path": (f"{base}/static/..%2F..%2Fserver.py", 404),
            "hidden static file": (f"{base}/static/.viewer.js", 404),
            "long static name": (f"{base}/static/{'a' * 5000}.js", 404),
            "the page with its token": (f"{base}/?token={token}", 200),
            "a static script": (f"{base}/static/viewer.js", 200),
        }
        got = {name: http_status(url) for name, (url, _) in cases.items()}
        assert got == {name: code for name, (_, code) in cases.items()}
    finally:
        handle.close()


def test_a_loopback_server_checks_hosts_without_500(playing):
    port = playing.server.port
    base = f"http://127.0.0.1:{port}"
    cases = {
        "a foreign name": ({"Host": f"evil.example:{port}"}, 403),
        "a name that only looks local": ({"Host": f"127.0.0.1.evil.example:{port}"}, 403),
        "an unclosed bracket": ({"Host": "[::1"}, 200),
        "another loopback address": ({"Host": f"127.0.0.2:{port}"}, 200),
        "IPv6 loopback": ({"Host": f"[::1]:{port}"}, 200),
        "no port": ({"Host": "localhost"}, 200),
        "garbage": ({"Host": "::::"}, 403),
    }
    got = {name: http_status(f"{base}/", headers) for name, (headers, _) in cases.items()}
    assert got == {name: code for name, (_, code) in cases.items()}


def test_the_url_printed_for_another_loopback_address_works():
    """`lfdvr view --host 127.0.0.2` prints handle.url: the page, the scripts and the
    WebSocket (with the page's own Origin) answer there."""
    try:
        probe = socket.create_server(("127.0.0.2", 0))
        probe.close()
    except OSError as exc:
        pytest.skip(f"cannot bind 127.0.0.2 here: {exc}")
    handle = small_viewer(host="127.0.0.2")
    try:
        url = handle.url
        assert url.startswith("http://127.0.0.2:") and handle.server.token is None
        origin = url.rstrip("/")

        async def run():
            async with aiohttp.ClientSession() as session:
                async with session.get(url) as r:
                    page = r.status
                async with session.get(origin + "/static/viewer.js") as r:
                    script = r.status
                ws = await session.ws_connect(
                    origin.replace("http://", "ws://") + "/ws", headers={"Origin": origin}
                )
                info = (await next_of(ws, "info"))["type"]
                await ws.close()
                return page, script, info

        assert run_async(run()) == (200, 200, "info")
    finally:
        handle.close()
