"""Fan-out of frames to WebSocket clients, with flow control by acknowledgement.

Each client has a mailbox holding only the newest frame it has not been sent
(a newer frame replaces it: latest wins), and at most `MAX_IN_FLIGHT` frames
sent but not yet acknowledged. A client that stops reading stops acknowledging,
so nothing more is sent to it and nothing queues for it; it is dropped when a
send or an acknowledgement takes longer than its timeout. Each client has its
own sender task: no lock is shared between clients.

Inbound, each client has an Inbox: its camera, transfer-function and playback
messages wait there merged into one per kind (the latest value of each field
wins), so a burst of them costs one application, not one per message. Its
messages are read at most `MESSAGES_PER_SECOND` (after a burst of
`MESSAGE_BURST`); beyond that its socket is not read, aiohttp's bounded queue
fills and the client's own sends wait (TCP back-pressure), costing nobody else.
"""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import time

log = logging.getLogger("lfdvr.viewer")

MAX_IN_FLIGHT = 2
MAX_TEXTS = 32  # queued text messages per client; the oldest go first when it lags
MESSAGES_PER_SECOND = 1000  # a client's messages read per second, sustained
MESSAGE_BURST = 1000  # ... and at once after a quiet spell
READ_BATCH = 50  # a client over its rate waits until this many messages may be read
READ_SLICE = 0.002  # s: the longest one client's messages are read without yielding


class Inbox:
    """A client's steering messages not yet applied, and the rate its messages are read at.

    `merge` folds a validated message into the pending change of its kind:
    "camera" and "tf" keep the latest value of each field; "playback" keeps the
    latest play/pause and fps, and a seek plus the steps after it. `take`
    returns the pending changes (in the order their kinds first arrived) and
    empties the inbox.
    """

    KINDS = {"camera": "camera", "tf": "tf"} | dict.fromkeys(
        ("play", "pause", "seek", "step", "fps"), "playback"
    )

    def __init__(self, rate: float = MESSAGES_PER_SECOND, burst: int = MESSAGE_BURST):
        self.rate, self.burst = float(rate), float(burst)
        self.tokens, self._stamp = self.burst, time.monotonic()
        self._slice = self._stamp
        self.pending: dict[str, dict] = {}
        self.received = self.merged = 0

    async def admit(self):
        """Returns once this client may have one more message read. Between messages
        it yields to the other clients at least every READ_SLICE seconds (not after
        each one: while other threads hold the GIL, every yield can cost milliseconds)."""
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self._stamp) * self.rate)
        self._stamp = now
        if self.tokens < 1:
            await asyncio.sleep((min(READ_BATCH, self.burst) - self.tokens) / self.rate)
            now = time.monotonic()
            self.tokens = min(self.burst, self.tokens + (now - self._stamp) * self.rate)
            self._stamp = self._slice = now
        elif now - self._slice >= READ_SLICE:
            await asyncio.sleep(0)
            self._slice = time.monotonic()
        self.tokens -= 1

    def merge(self, msg: dict, current_preset: str | None = None) -> bool:
        """Folds `msg` in; True when it joined a change already pending (coalesced)."""
        kind = msg["type"]
        group = self.KINDS[kind]
        coalesced = group in self.pending
        self.received += 1
        self.merged += coalesced
        change = self.pending.setdefault(group, {})
        fields = {k: v for k, v in msg.items() if k != "type"}
        if group == "playback":
            if kind in ("play", "pause"):
                change["playing"] = kind == "play"
            elif kind == "seek":
                change.update(base=msg["step"], delta=0, request="seek")
            elif kind == "step":
                change["delta"] = change.get("delta", 0) + msg["delta"]
                change.setdefault("request", "step")
            else:
                change["fps"] = msg["fps"]
        elif group == "tf":
            # A preset named without points brings its own curve when it changes the preset.
            if "preset" in fields and "points" not in fields:
                if change.get("preset", current_preset) != fields["preset"]:
                    change.pop("points", None)
            change.update(fields)
        else:
            change.update(fields)
        return coalesced

    def take(self) -> dict[str, dict]:
        pending, self.pending = self.pending, {}
        return pending


class Client:
    def __init__(self, ws, *, send_timeout: float, ack_timeout: float):
        self.ws = ws
        self.send_timeout, self.ack_timeout = send_timeout, ack_timeout
        self.mailbox: tuple[int, bytes, float] | None = None
        self.texts: collections.deque[str] = collections.deque(maxlen=MAX_TEXTS)
        self.in_flight: dict[int, tuple[float, float]] = {}  # frame id -> (render done, sent)
        self.wake = asyncio.Event()
        self.sent = self.replaced = 0
        self.latency = self.send_time = None  # seconds, smoothed
        self.closed = False
        self.task: asyncio.Task | None = None
        self.inbox = Inbox()

    def offer(self, frame_id: int, data: bytes, done: float):
        if self.mailbox is not None:
            self.replaced += 1
        self.mailbox = (frame_id, data, done)
        self.wake.set()

    def say(self, message: dict):
        self.say_text(json.dumps(message, separators=(",", ":")))

    def say_text(self, text: str):
        self.texts.append(text)
        self.wake.set()

    def ack(self, frame_id: int) -> bool:
        if frame_id not in self.in_flight:
            return False
        now = time.time()
        for fid in [f for f in self.in_flight if f <= frame_id]:
            done, _ = self.in_flight.pop(fid)
            if fid == frame_id:
                self.latency = _smooth(self.latency, now - done)
        self.wake.set()
        return True

    def stats(self) -> dict:
        def ms(s):
            return None if s is None else round(1000 * s, 2)

        return {
            "type": "stats",
            "latency_ms": ms(self.latency),
            "send_ms": ms(self.send_time),
            "replaced": self.replaced,
            "sent": self.sent,
        }

    async def run(self):
        """Send what the mailbox and the text queue hold, within the in-flight window."""
        last_stats = time.monotonic()
        try:
            while not self.closed:
                if len(self.in_flight) >= MAX_IN_FLIGHT:
                    oldest = min(sent for _, sent in self.in_flight.values())
                    if time.monotonic() - oldest > self.ack_timeout:
                        log.info(
                            "dropping a client: no acknowledgement for %.0f s", self.ack_timeout
                        )
                        break
                try:
                    await asyncio.wait_for(self.wake.wait(), min(1.0, self.ack_timeout))
                except asyncio.TimeoutError:
                    pass
                self.wake.clear()
                if time.monotonic() - last_stats >= 1.0:
                    last_stats = time.monotonic()
                    self.texts.append(json.dumps(self.stats()))
                while self.texts:
                    await self._send(self.ws.send_str, self.texts.popleft())
                if self.mailbox is not None and len(self.in_flight) < MAX_IN_FLIGHT:
                    frame_id, data, done = self.mailbox
                    self.mailbox = None
                    self.in_flight[frame_id] = (done, time.monotonic())
                    t0 = time.perf_counter()
                    await self._send(self.ws.send_bytes, data)
                    self.send_time = _smooth(self.send_time, time.perf_counter() - t0)
                    self.sent += 1
                    if self.mailbox is not None:
                        self.wake.set()
        except (asyncio.TimeoutError, ConnectionError, RuntimeError) as exc:
            log.info("dropping a client: %s", type(exc).__name__)
        finally:
            self.closed = True
            self.mailbox = None
            self.texts.clear()
            if not self.ws.closed:
                await self.ws.close()

    async def _send(self, send, payload):
        await asyncio.wait_for(send(payload), self.send_timeout)


class Hub:
    """The set of connected clients; publish() and say_all() run on the event loop."""

    def __init__(self, *, send_timeout: float = 10.0, ack_timeout: float = 30.0):
        self.clients: set[Client] = set()
        self.send_timeout, self.ack_timeout = send_timeout, ack_timeout
        self.published = 0
        self.latest: tuple[int, bytes, float] | None = None  # what a new client sees first

    def add(self, ws) -> Client:
        client = Client(ws, send_timeout=self.send_timeout, ack_timeout=self.ack_timeout)
        client.task = asyncio.get_running_loop().create_task(client.run())
        self.clients.add(client)
        if self.latest is not None:  # its latency counts from now, not from its render
            client.offer(self.latest[0], self.latest[1], time.time())
        return client

    def remove(self, client: Client):
        client.closed = True
        client.wake.set()
        self.clients.discard(client)

    def publish(self, frame_id: int, data: bytes, done: float):
        self.published += 1
        self.latest = (frame_id, data, done)
        for client in list(self.clients):
            if client.closed:
                self.clients.discard(client)
            elif getattr(client, "side", None) != "client":  # a page that renders gets volumes
                client.offer(frame_id, data, done)

    def say_all(self, message: dict):
        text = json.dumps(message, separators=(",", ":"))
        for client in list(self.clients):
            client.say_text(text)


def _smooth(old, new, k=0.2):
    return new if old is None else (1 - k) * old + k * new
