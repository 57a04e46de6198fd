"""Real-time setup (degrading with one warning each) and systemd sd_notify."""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from firmware_py.service.config import RealtimeConfig
from firmware_py.service.rtsetup import LinuxRealtimeOps, apply_realtime
from firmware_py.service.sdnotify import SdNotifier

from .conftest import Rig
from .step_patch import replace_step


class RefusingOps:
    """Every call refused, as for an unprivileged user without limits."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def set_affinity(self, cpus: set[int]) -> None:
        self.calls.append("affinity")
        raise OSError(22, "Invalid argument")

    def set_timer_slack(self, ns: int) -> None:
        self.calls.append("slack")
        raise OSError(1, "Operation not permitted")

    def lock_memory(self) -> None:
        self.calls.append("mlockall")
        raise OSError(12, "Cannot allocate memory")

    def set_fifo(self, priority: int) -> None:
        self.calls.append(f"fifo {priority}")
        raise PermissionError(1, "Operation not permitted")

    def freeze_gc(self) -> None:
        self.calls.append("gc")
        raise AttributeError("no gc.freeze")

    def limit_idle_latency(self, us: int) -> Callable[[], None]:
        self.calls.append(f"idle {us}")
        raise PermissionError(13, "Permission denied")


class AcceptingOps(RefusingOps):
    def set_affinity(self, cpus: set[int]) -> None:
        self.calls.append(f"affinity {sorted(cpus)}")

    def set_timer_slack(self, ns: int) -> None:
        self.calls.append(f"slack {ns}")

    def lock_memory(self) -> None:
        self.calls.append("mlockall")

    def set_fifo(self, priority: int) -> None:
        self.calls.append(f"fifo {priority}")

    def freeze_gc(self) -> None:
        self.calls.append("gc")

    def limit_idle_latency(self, us: int) -> Callable[[], None]:
        self.calls.append(f"idle {us}")
        return lambda: self.calls.append("idle released")


FULL = RealtimeConfig(
    sched_fifo_priority=80, cpu_affinity=(1,), mlockall=True, gc_freeze=True, idle_latency_us=0
)


def test_refused_steps_degrade_with_one_warning_each(caplog: pytest.LogCaptureFixture) -> None:
    ops = RefusingOps()
    with caplog.at_level(logging.WARNING):
        report = apply_realtime(FULL, ops)
    assert ops.calls == ["affinity", "slack", "mlockall", "fifo 80", "idle 0", "gc"]
    assert sorted(report.refused) == sorted(report.steps)
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 6
    assert "SCHED_FIFO priority 80" in " ".join(r.getMessage() for r in warnings)


def test_accepted_and_skipped_steps() -> None:
    ops = AcceptingOps()
    report = apply_realtime(FULL, ops)
    assert ops.calls == ["affinity [1]", "slack 1", "mlockall", "fifo 80", "idle 0", "gc"]
    assert set(report.steps.values()) == {"applied"} and report.refused == []
    report.release()
    report.release()  # idempotent
    assert ops.calls[-1] == "idle released" and ops.calls.count("idle released") == 1
    ops = AcceptingOps()
    report = apply_realtime(RealtimeConfig(gc_freeze=False, timer_slack=False), ops)
    assert ops.calls == [] and set(report.steps.values()) == {"skipped"}


def test_idle_limit_holds_the_pm_qos_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import struct

    from firmware_py.service import rtsetup

    qos = tmp_path / "cpu_dma_latency"
    qos.write_bytes(b"")
    monkeypatch.setattr(rtsetup, "CPU_DMA_LATENCY", str(qos))
    opened = len(os.listdir("/proc/self/fd"))
    release = LinuxRealtimeOps().limit_idle_latency(10)
    assert struct.unpack("=i", qos.read_bytes()) == (10,)
    assert len(os.listdir("/proc/self/fd")) == opened + 1  # held open: the limit stays
    release()
    release()  # idempotent: the descriptor is closed once
    assert len(os.listdir("/proc/self/fd")) == opened


def test_idle_limit_refused_without_the_device(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from firmware_py.service import rtsetup

    monkeypatch.setattr(rtsetup, "CPU_DMA_LATENCY", str(tmp_path / "absent"))
    report = apply_realtime(RealtimeConfig(gc_freeze=False, timer_slack=False, idle_latency_us=0))
    assert report.steps["idle_latency"].startswith("refused") and report.undo == []


def test_real_affinity_call_with_the_current_set() -> None:
    current = os.sched_getaffinity(0)
    LinuxRealtimeOps().set_affinity(set(current))  # harmless: no change
    assert os.sched_getaffinity(0) == current


# -- sd_notify ------------------------------------------------------------------------------


@pytest.fixture
def notify_socket(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    """A bound datagram socket standing in for systemd's."""
    path = str(tmp_path / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.setblocking(False)
    yield path, sock
    sock.close()


def _read_all(sock: socket.socket) -> list[str]:
    out = []
    while True:
        try:
            out.append(sock.recv(4096).decode())
        except BlockingIOError:
            return out


def test_no_socket_is_a_no_op() -> None:
    n = SdNotifier({})
    assert not n.enabled and not n.ready() and not n.watchdog(0)
    assert not SdNotifier({"NOTIFY_SOCKET": "/x"}, enabled=False).enabled


def test_ready_status_stopping(notify_socket: tuple[str, socket.socket]) -> None:
    path, sock = notify_socket
    n = SdNotifier({"NOTIFY_SOCKET": path})
    assert n.ready("unit 1") and n.status("ok") and n.stopping()
    assert _read_all(sock) == ["READY=1\nSTATUS=unit 1", "STATUS=ok", "STOPPING=1"]
    assert n.watchdog_interval_ns is None and not n.watchdog(0)
    n.close()


def test_abstract_namespace_socket() -> None:
    name = f"pss-test-notify-{os.getpid()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.setblocking(False)
    try:
        n = SdNotifier({"NOTIFY_SOCKET": "@" + name})
        assert n.ready()
        assert _read_all(sock) == ["READY=1"]
        n.close()
    finally:
        sock.close()


def test_watchdog_rate_limit_and_pid(notify_socket: tuple[str, socket.socket]) -> None:
    path, sock = notify_socket
    n = SdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "400000"})
    assert n.watchdog_interval_ns == 100_000_000
    sent = [n.watchdog(t) for t in (0, 50_000_000, 100_000_000, 150_000_000, 250_000_000)]
    assert sent == [True, False, True, False, True]
    assert _read_all(sock) == ["WATCHDOG=1"] * 3
    other = SdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000", "WATCHDOG_PID": "1"})
    assert other.watchdog_interval_ns is None
    n.close()


def test_send_failure_is_counted_not_raised(tmp_path: Path) -> None:
    n = SdNotifier({"NOTIFY_SOCKET": str(tmp_path / "absent")})
    assert not n.ready() and not n.stopping()
    assert n.errors == 2 and n.sent == 0
    n.close()


def test_loop_sends_ready_watchdog_while_healthy_and_stopping(
    make_rig: Callable[..., Rig], notify_socket: tuple[str, socket.socket]
) -> None:
    path, sock = notify_socket
    notifier = SdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1"})  # every cycle
    rig = make_rig(notifier=notifier)
    rig.cycles(3)
    assert _read_all(sock) == ["READY=1\nSTATUS=unit 1 at 20 Hz"] + ["WATCHDOG=1"] * 3

    def broken(*args: object, **kwargs: object) -> object:
        raise RuntimeError("boom")

    undo = replace_step(rig.service, broken)
    rig.cycles(2)
    undo()
    rig.cycles(3)
    assert _read_all(sock) == []  # unhealthy during the recovery hold
    rig.cycles(20)
    assert "WATCHDOG=1" in _read_all(sock)
    rig.service.shutdown()
    assert _read_all(sock) == ["STOPPING=1"]
