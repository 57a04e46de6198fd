"""Repeated library warnings are rate limited in the log (issue 11, a flood on the bus)."""

from __future__ import annotations

import logging
import socket
import threading

import pytest

from protocol.lograte import RateLimitFilter, rate_limit_library_logs


class _Capture(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


def _junk_server(n_lines: int) -> tuple[socket.socket, threading.Thread]:
    """A socketcand look-alike on 127.0.0.1 that completes the handshake, then sends
    ``n_lines`` lines that are not frames (python-can warns once per line)."""
    lst = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    lst.bind(("127.0.0.1", 0))
    lst.listen(1)

    def serve() -> None:
        conn, _ = lst.accept()
        with conn:
            conn.sendall(b"< hi >")
            conn.recv(64)
            conn.sendall(b"< ok >")
            conn.recv(64)
            conn.sendall(b"< ok >")
            conn.sendall(b"< bogus >" * n_lines)
            conn.recv(64)  # until the client closes

    t = threading.Thread(target=serve, name="junk-socketcand")
    t.start()
    return lst, t


@pytest.mark.parametrize("limited", [False, True])
def test_a_flood_of_python_can_warnings_is_rate_limited(limited: bool) -> None:
    import can

    n = 500
    lst, thread = _junk_server(n)
    cap = _Capture()
    root = logging.getLogger()
    root.addHandler(cap)
    flt = rate_limit_library_logs([cap], burst=5, interval_s=60.0) if limited else None
    bus = None
    try:
        bus = can.Bus(
            interface="socketcand", host="127.0.0.1", port=lst.getsockname()[1], channel="x"
        )
        misses = 0
        while misses < 2:  # every line is parsed (and warned about) inside recv
            misses = misses + 1 if bus.recv(timeout=0.3) is None else 0
    finally:
        if bus is not None:
            bus.shutdown()
        thread.join(5.0)
        lst.close()
        root.removeHandler(cap)
    # python-can warns twice per line ("Could not parse", "Invalid Frame"), and once per TCP
    # segment that ends inside a line ("Got incomplete message")
    warned = [r for r in cap.records if r.name.startswith("can.") and r.levelno >= 30]
    sites = {(r.pathname, r.lineno) for r in warned}
    if limited:
        assert flt is not None
        assert len(sites) <= 3 and len(warned) <= 5 * len(sites)
        assert flt.suppressed >= 2 * n - 5 * len(sites)
    else:  # what a flood does to the log without the filter
        assert len(warned) >= 2 * n


def test_other_loggers_pass_and_the_next_record_says_how_many_were_held() -> None:
    t = [0.0]
    f = RateLimitFilter(prefixes=("can",), burst=1, interval_s=10.0, clock=lambda: t[0])

    def rec(name: str, line: int = 1) -> logging.LogRecord:
        return logging.LogRecord(name, logging.WARNING, "x.py", line, "bad %d", (7,), None)

    assert all(f.filter(rec("firmware_py.service")) for _ in range(10))
    assert f.filter(rec("can.interfaces.socketcand")) is True
    assert [f.filter(rec("can.interfaces.socketcand")) for _ in range(3)] == [False] * 3
    assert f.filter(rec("can.interfaces.socketcand", line=2)) is True  # another call site
    t[0] = 10.0
    r = rec("can.interfaces.socketcand")
    assert f.filter(r) is True
    assert r.getMessage() == "bad 7 (3 similar messages suppressed)"
    assert f.filter(rec("canary")) is True  # not under "can"
