"""A CAN bus over loopback TCP: a tiny socketcand-compatible hub.

The embedded default transport for HIL runs on any machine, without root or kernel
modules. The hub speaks the subset of the `socketcand <https://github.com/linux-can/socketcand>`_
ASCII protocol that python-can's ``socketcand`` interface uses, so every process — the plant
emulator, each controller, a monitor — opens an ordinary python-can bus::

    can.Bus(interface="socketcand", host="127.0.0.1", port=PORT, channel="pss0")

Protocol (each message ``< … >``): the hub greets ``< hi >``; the client sends
``< open CHANNEL >`` → ``< ok >`` and ``< rawmode >`` → ``< ok >``; from then on the client
sends ``< send ID LEN B0 B1 … >`` and receives ``< frame ID SEC.USEC HEXDATA >``. Semantics
are SocketCAN's with local loopback: a frame sent by one client reaches every *other* client
in raw mode on the same channel, in order. Malformed lines are counted and dropped; a client
that misbehaves or disconnects is closed without affecting the others.

Receive filters (this hub's extension of raw mode; socketcand itself has none there): a
client may send ``< rawfilter N ID MASK KIND … >`` with N filters, each an identifier and a
mask in hex and KIND ``s`` (standard IDs only), ``e`` (extended only) or ``a`` (both); the hub
then relays to it only the frames that match one of them (``id & mask == ID & mask``,
SocketCAN's ``CAN_RAW_FILTER`` rule), so a flood of other IDs never reaches the client's
process. ``< rawfilter 0 >`` receives everything again. :class:`protocol.hub_client.HubClientBus`
(what :func:`protocol.bus.open_bus` opens for ``socketcand``) sends it for python-can's
``can_filters``; the hub sends no reply.

The hub binds to 127.0.0.1 only. It runs one I/O thread (``select``), which is idle between
frames; it belongs in the plant process, never in the controller.
"""

from __future__ import annotations

import contextlib
import logging
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

LOOPBACK = "127.0.0.1"
_MAX_LINE = 256
_RAW_DELAY_S = 0.02
"""Pause between the rawmode ``< ok >`` and the first relayed frame: python-can's client
reads its handshake replies with single ``recv`` calls and compares them exactly, so a frame
must not arrive in the same TCP segment as the ``< ok >``."""


@dataclass
class HubStats:
    """Counters of a :class:`SocketcandHub`."""

    clients_accepted: int = 0
    clients_closed: int = 0
    frames_in: int = 0
    frames_out: int = 0
    frames_filtered: int = 0
    """Frames not relayed to a client because they matched none of its filters."""
    malformed: int = 0


@dataclass
class _Client:
    sock: socket.socket
    addr: tuple[str, int]
    buf: bytes = b""
    channel: str | None = None
    raw: bool = False
    raw_since: float = 0.0
    out: bytearray = field(default_factory=bytearray)
    filters: tuple[tuple[int, int, bool | None], ...] | None = None
    """(id, mask, extended or None for both) per filter; None relays everything."""


def _parse_rawfilter(body: str) -> tuple[tuple[int, int, bool | None], ...] | None:
    """``rawfilter N ID MASK KIND …`` → the filters (empty for N = 0); None if malformed."""
    parts = body.split()
    if len(parts) < 2 or parts[0] != "rawfilter":
        return None
    try:
        n = int(parts[1])
    except ValueError:
        return None
    if not 0 <= n <= 512 or len(parts) != 2 + 3 * n:
        return None
    out = []
    for i in range(n):
        ident_s, mask_s, kind = parts[2 + 3 * i : 5 + 3 * i]
        try:
            ident, mask = int(ident_s, 16), int(mask_s, 16)
        except ValueError:
            return None
        if not (0 <= ident <= 0x1FFFFFFF and 0 <= mask <= 0x1FFFFFFF) or kind not in "sea":
            return None
        out.append((ident, mask, {"s": False, "e": True, "a": None}[kind]))
    return tuple(out)


def _matches(filters: tuple[tuple[int, int, bool | None], ...], ident: int, ext: bool) -> bool:
    for can_id, mask, extended in filters:
        if extended is not None and extended is not ext:
            continue
        if (can_id ^ ident) & mask == 0:
            return True
    return False


def _parse_send(body: str) -> tuple[str, bytes] | None:
    """``send ID LEN B…`` → (ID as sent, payload); None if malformed."""
    parts = body.split()
    if len(parts) < 3 or parts[0] != "send":
        return None
    can_id, length_s, data_s = parts[1], parts[2], parts[3:]
    try:
        ident = int(can_id, 16)
        length = int(length_s, 16)
        payload = bytes(int(b, 16) for b in data_s)
    except ValueError:
        return None
    if len(can_id) not in (3, 8) or ident < 0 or ident > 0x1FFFFFFF:
        return None
    if length != len(payload) or length > 8:
        return None
    return can_id.upper(), payload


class SocketcandHub:
    """A socketcand-compatible CAN hub on 127.0.0.1.

    Parameters
    ----------
    port:
        TCP port; 0 picks a free one (read :attr:`port` after :meth:`start`).

    Examples
    --------
    >>> hub = SocketcandHub()
    >>> hub.start()
    >>> hub.port > 0
    True
    >>> hub.stop()
    """

    def __init__(self, port: int = 0) -> None:
        self._requested_port = port
        self.port = 0
        self.stats = HubStats()
        self._sel = selectors.DefaultSelector()
        self._listener: socket.socket | None = None
        self._clients: dict[int, _Client] = {}
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake_r, self._wake_w = socket.socketpair()

    # -- lifecycle --------------------------------------------------------------------------
    def start(self) -> None:
        """Bind, listen and start the I/O thread."""
        lst = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        lst.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        lst.bind((LOOPBACK, self._requested_port))
        lst.listen(16)
        lst.setblocking(False)
        self._listener = lst
        self.port = lst.getsockname()[1]
        self._sel.register(lst, selectors.EVENT_READ, "listen")
        self._wake_r.setblocking(False)
        self._sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        self._thread = threading.Thread(target=self._run, name=f"can-hub:{self.port}", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and close every socket."""
        self._stop.set()
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for c in list(self._clients.values()):
            self._close(c)
        if self._listener is not None:
            with contextlib.suppress(KeyError, ValueError):
                self._sel.unregister(self._listener)
            self._listener.close()
        self._sel.close()
        self._wake_r.close()
        self._wake_w.close()

    def __enter__(self) -> SocketcandHub:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def client_count(self) -> int:
        """Clients in raw mode."""
        return sum(1 for c in self._clients.values() if c.raw)

    # -- I/O loop ---------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                events = self._sel.select(timeout=0.5)
            except OSError:
                break
            for key, mask in events:
                if key.data == "listen":
                    self._accept()
                elif key.data == "wake":
                    with contextlib.suppress(OSError):
                        self._wake_r.recv(64)
                else:
                    client = self._clients.get(key.fd)
                    if client is None:
                        continue
                    if mask & selectors.EVENT_READ:
                        self._read(client)
                    if mask & selectors.EVENT_WRITE and key.fd in self._clients:
                        self._flush(client)

    def _accept(self) -> None:
        assert self._listener is not None
        try:
            sock, addr = self._listener.accept()
        except OSError:
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client = _Client(sock, addr)
        self._clients[sock.fileno()] = client
        self._sel.register(sock, selectors.EVENT_READ, "client")
        self.stats.clients_accepted += 1
        self._queue(client, b"< hi >")

    def _close(self, client: _Client) -> None:
        fd = client.sock.fileno()
        if fd in self._clients:
            del self._clients[fd]
            with contextlib.suppress(KeyError, ValueError):
                self._sel.unregister(client.sock)
            self.stats.clients_closed += 1
        client.sock.close()

    def _read(self, client: _Client) -> None:
        try:
            data = client.sock.recv(4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._close(client)
            return
        if not data:
            self._close(client)
            return
        client.buf += data
        while True:
            start = client.buf.find(b"<")
            end = client.buf.find(b">", start + 1) if start >= 0 else -1
            if start < 0:
                client.buf = b""
                break
            if end < 0:
                if len(client.buf) - start > _MAX_LINE:
                    self.stats.malformed += 1
                    client.buf = b""
                break
            line = client.buf[start + 1 : end].decode("ascii", "replace").strip()
            client.buf = client.buf[end + 1 :]
            self._handle(client, line)
            if client.sock.fileno() not in self._clients:
                return

    def _handle(self, client: _Client, line: str) -> None:
        if client.channel is None:
            parts = line.split()
            if len(parts) == 2 and parts[0] == "open":
                client.channel = parts[1]
                self._queue(client, b"< ok >")
            else:
                self.stats.malformed += 1
                self._queue(client, b"< error could not open bus >")
            return
        if not client.raw:
            if line == "rawmode":
                client.raw = True
                client.raw_since = time.monotonic()
                self._queue(client, b"< ok >")
            else:
                self.stats.malformed += 1
            return
        if line.startswith("rawfilter"):
            filters = _parse_rawfilter(line)
            if filters is None:
                self.stats.malformed += 1
            else:
                client.filters = filters or None
            return
        parsed = _parse_send(line)
        if parsed is None:
            self.stats.malformed += 1
            return
        self.stats.frames_in += 1
        can_id, payload = parsed
        ident, ext = int(can_id, 16), len(can_id) == 8
        msg: bytes | None = None
        now = time.monotonic()
        for other in list(self._clients.values()):
            if (
                other is not client
                and other.raw
                and other.channel == client.channel
                and now - other.raw_since >= _RAW_DELAY_S
            ):
                if other.filters is not None and not _matches(other.filters, ident, ext):
                    self.stats.frames_filtered += 1
                    continue
                if msg is None:
                    ts = time.time()
                    msg = f"< frame {can_id} {ts:.6f} {payload.hex().upper()} >".encode("ascii")
                self._queue(other, msg)
                self.stats.frames_out += 1

    def _queue(self, client: _Client, data: bytes) -> None:
        client.out += data
        self._flush(client)

    def _flush(self, client: _Client) -> None:
        if not client.out:
            return
        try:
            n = client.sock.send(client.out)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError:
            self._close(client)
            return
        del client.out[:n]
        if client.sock.fileno() not in self._clients:
            return
        want = selectors.EVENT_READ | (selectors.EVENT_WRITE if client.out else 0)
        with contextlib.suppress(KeyError, ValueError):
            self._sel.modify(client.sock, want, "client")
        if len(client.out) > 1 << 20:  # a client that stopped reading: cut it loose
            log.warning("can hub: dropping client %s that does not read", client.addr)
            self._close(client)
