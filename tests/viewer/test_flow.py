"""Flow control, cleanup, error replies and access checks, with raw WebSocket clients."""

from __future__ import annotations

import asyncio
import json
import os
import time

import aiohttp
import numpy as np
import pytest
from conftest import small_viewer

from lfdvr.viewer import encode
from lfdvr.viewer.hub import MAX_IN_FLIGHT
from lfdvr.viewer.protocol import pack_frame, unpack_frame


def run_async(coro):
    """asyncio.run in a thread of its own: Playwright's sync API may hold this thread's loop."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as pool:
        return pool.submit(asyncio.run, coro).result()


def ws_url(handle):
    base, _, query = handle.url.partition("?")
    return base.replace("http://", "ws://").rstrip("/") + "/ws" + (f"?{query}" if query else "")


def rss_bytes() -> int:
    with open(f"/proc/{os.getpid()}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


async def next_of(ws, kind, timeout=20.0):
    """The next text message of type `kind` (frames and other texts are skipped)."""
    deadline = time.monotonic() + timeout
    while True:
        msg = await ws.receive(timeout=max(0.1, deadline - time.monotonic()))
        if msg.type == aiohttp.WSMsgType.TEXT:
            data = json.loads(msg.data)
            if data["type"] == kind:
                return data
        elif msg.type != aiohttp.WSMsgType.BINARY:
            raise AssertionError(f"connection ended: {msg.type}")


async def next_frame(ws, timeout=30.0, ack=True):
    deadline = time.monotonic() + timeout
    while True:
        msg = await ws.receive(timeout=max(0.1, deadline - time.monotonic()))
        if msg.type == aiohttp.WSMsgType.BINARY:
            header, payload = unpack_frame(msg.data)
            if ack:
                await ws.send_str(json.dumps({"type": "ack", "frame": header["frame"]}))
            return header, payload
        if msg.type not in (aiohttp.WSMsgType.TEXT,):
            raise AssertionError(f"connection ended: {msg.type}")


@pytest.fixture(scope="module")
def viewer():
    handle = small_viewer()
    yield handle
    handle.close()


def noise_payloads(n=4, shape=(768, 1024, 3)):
    rng = np.random.default_rng(0)
    return [encode.encode_jpeg(rng.integers(0, 256, shape, dtype=np.uint8), 90) for _ in range(n)]


def test_a_stalled_client_neither_grows_memory_nor_slows_another(viewer):
    server = viewer.server
    payloads = noise_payloads()
    frame_bytes = len(payloads[0])
    assert frame_bytes > 500_000  # 250 queued frames would be > 120 MB

    async def run():
        async with aiohttp.ClientSession() as session:

            async def counting_client(received, stop):
                async with session.ws_connect(ws_url(viewer)) as ws:
                    while not stop.is_set():
                        try:
                            msg = await ws.receive(timeout=0.2)
                        except asyncio.TimeoutError:
                            continue
                        if msg.type == aiohttp.WSMsgType.BINARY:
                            header, _ = unpack_frame(msg.data)
                            received.append(header["frame"])
                            await ws.send_str(json.dumps({"type": "ack", "frame": header["frame"]}))

            async def publish(first, count):
                for k in range(count):
                    fid = first + k
                    data = pack_frame({"frame": fid}, payloads[k % len(payloads)])
                    server._loop.call_soon_threadsafe(server.hub.publish, fid, data, time.time())
                    await asyncio.sleep(0.01)
                await asyncio.sleep(0.5)

            async def phase(first, count, stalled):
                received, stop = [], asyncio.Event()
                task = asyncio.create_task(counting_client(received, stop))
                await asyncio.sleep(0.5)
                stall = None
                if stalled:  # connects, then never reads nor acknowledges
                    stall = await session.ws_connect(ws_url(viewer))
                    await asyncio.sleep(0.3)
                rss0 = rss_bytes()
                await publish(first, count)
                rss1 = rss_bytes()
                mine = [c for c in server.hub.clients if c is not None]
                stop.set()
                await task
                stats = [
                    (
                        len(c.in_flight),
                        c.mailbox is not None,
                        c.ws._req.transport.get_write_buffer_size() if c.ws._req.transport else 0,
                    )
                    for c in mine
                ]
                if stall is not None:
                    await stall.close()
                got = [f for f in received if first <= f < first + count]
                return len(got) / count, rss1 - rss0, stats

            alone, _, _ = await phase(10_000, 100, stalled=False)
            shared, growth, stats = await phase(20_000, 250, stalled=True)
            return alone, shared, growth, stats

    alone, shared, growth, stats = run_async(run())
    # The stalled client holds at most its window and one mailbox frame, nothing more.
    for in_flight, _, buffered in stats:
        assert in_flight <= MAX_IN_FLIGHT
        assert buffered <= (MAX_IN_FLIGHT + 1) * frame_bytes
    assert growth < 60 * 2**20, f"RSS grew {growth / 2**20:.0f} MiB while 250 frames streamed"
    # The reading client gets (nearly) every frame with or without the stalled one.
    assert alone > 0.8 and shared > 0.8 * alone, (alone, shared)


def test_a_client_that_stops_acknowledging_is_dropped():
    handle = small_viewer(ack_timeout=1.0)
    try:
        server = handle.server

        async def run():
            async with aiohttp.ClientSession() as session:
                ws = await session.ws_connect(ws_url(handle))
                await next_frame(ws, ack=False)
                for fid in (100, 101, 102):
                    data = pack_frame({"frame": fid}, b"x")
                    server._loop.call_soon_threadsafe(server.hub.publish, fid, data, time.time())
                for _ in range(100):
                    msg = await ws.receive(timeout=10)
                    if msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED):
                        return True
                return False

        assert run_async(run())
        deadline = time.monotonic() + 10
        while server.hub.clients and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not server.hub.clients
    finally:
        handle.close()


def test_a_disconnected_client_is_cleaned_up(viewer):
    server = viewer.server

    async def run():
        async with aiohttp.ClientSession() as session:
            ws = await session.ws_connect(ws_url(viewer))
            await next_of(ws, "info")
            assert len(server.hub.clients) >= 1
            clients = set(server.hub.clients)
            await ws.close()
            return clients

    clients = run_async(run())
    deadline = time.monotonic() + 10
    while (
        any(c in server.hub.clients or not c.task.done() for c in clients)
        and time.monotonic() < deadline
    ):
        time.sleep(0.05)
    assert not any(c in server.hub.clients for c in clients)
    assert all(c.task.done() and c.mailbox is None for c in clients)


BAD_MESSAGES = [
    ("malformed", "{not json", "not valid JSON"),
    ("oversized", json.dumps({"type": "play", "pad": "x" * 20_000}), "larger than"),
    ("out of range", '{"type": "camera", "elevation": 120}', "must lie in"),
    ("wrong type", '{"type": "camera", "zoom": "far"}', "finite number"),
    ("unknown type", '{"type": "reboot"}', "unknown message type"),
    ("unknown field", '{"type": "play", "speed": 2}', "unknown field"),
    ("no such step", '{"type": "seek", "step": 999}', "outside"),
    ("unknown preset", '{"type": "tf", "preset": "plasma"}', "unknown preset"),
    ("stray ack", '{"type": "ack", "frame": 123456}', "not awaiting"),
]


def test_bad_messages_get_error_replies_and_the_stream_goes_on(viewer):
    async def run():
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(ws_url(viewer)) as ws:
                await next_of(ws, "info")
                await next_frame(ws)
                replies = {}
                for name, text, _ in BAD_MESSAGES:
                    await ws.send_str(text)
                    replies[name] = await next_of(ws, "error")
                await ws.send_bytes(b"\x00binary")
                replies["binary"] = await next_of(ws, "error")
                # Still steerable, and frames still come.
                await ws.send_str('{"type": "seek", "step": 3}')
                while True:
                    header, _ = await next_frame(ws)
                    if header.get("step") == 3:
                        break
                return replies

    replies = run_async(run())
    for name, _, reason in BAD_MESSAGES:
        assert reason in replies[name]["message"], (name, replies[name])
    assert replies["out of range"]["request"] == "camera"
    assert "binary" in replies["binary"]["message"]


def test_a_non_loopback_server_requires_its_token_and_checks_origin():
    handle = small_viewer(host="0.0.0.0")
    try:
        token = handle.server.token
        assert token and len(token) >= 16 and f"token={token}" in handle.url
        port = handle.server.port
        base = f"http://127.0.0.1:{port}"

        async def run():
            async with aiohttp.ClientSession() as session:
                codes = {}
                for name, url in [
                    ("none", f"{base}/"),
                    ("wrong", f"{base}/?token=guess"),
                    ("right", f"{base}/?token={token}"),
                ]:
                    async with session.get(url) as r:
                        codes[name] = r.status
                for name, url, headers in [
                    ("ws none", f"ws://127.0.0.1:{port}/ws", {}),
                    ("ws wrong", f"ws://127.0.0.1:{port}/ws?token=guess", {}),
                    (
                        "ws foreign origin",
                        f"ws://127.0.0.1:{port}/ws?token={token}",
                        {"Origin": "http://evil.example"},
                    ),
                ]:
                    try:
                        ws = await session.ws_connect(url, headers=headers)
                        await ws.close()
                        codes[name] = 101
                    except aiohttp.WSServerHandshakeError as exc:
                        codes[name] = exc.status
                ws = await session.ws_connect(
                    f"ws://127.0.0.1:{port}/ws?token={token}", headers={"Origin": base}
                )
                codes["ws right"] = (await next_of(ws, "info"))["type"]
                await ws.close()
                return codes

        codes = run_async(run())
        assert codes == {
            "none": 403,
            "wrong": 403,
            "right": 200,
            "ws none": 403,
            "ws wrong": 403,
            "ws foreign origin": 403,
            "ws right": "info",
        }
    finally:
        handle.close()


def test_a_loopback_server_refuses_foreign_origins_and_hosts(viewer):
    port = viewer.server.port

    async def run():
        async with aiohttp.ClientSession() as session:
            out = {}
            for name, headers in [
                ("origin", {"Origin": "http://evil.example"}),
                ("host", {"Host": f"evil.example:{port}"}),
            ]:
                try:
                    ws = await session.ws_connect(f"ws://127.0.0.1:{port}/ws", headers=headers)
                    await ws.close()
                    out[name] = 101
                except aiohttp.WSServerHandshakeError as exc:
                    out[name] = exc.status
            return out

    assert run_async(run()) == {"origin": 403, "host": 403}
    assert viewer.server.token is None and "token" not in viewer.url
