"""The site zenoh configuration on loopback: mTLS and the access-control list.

A client without a certificate cannot connect; a "viewer" may subscribe to telemetry but
gets no answer from cmd; an "operator" may change the mode.
"""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import threading
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path

import pytest

from firmware_py.telemetry import CommandRequest, TelemetryPublisher, ZenohSink

ROOT = Path(__file__).resolve().parents[2]
ZDIR = ROOT / "deploy" / "zenoh"

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _render(template: str, out: Path, **subs: str) -> Path:
    text = (ZDIR / template).read_text()
    for k, v in subs.items():
        text = text.replace(f"@{k}@", v)
    out.write_text(text)
    return out


@pytest.fixture
def site(tmp_path: Path) -> Iterator[tuple[Path, int, deque[CommandRequest]]]:
    tls = tmp_path / "tls"
    subprocess.run(
        ["sh", str(ZDIR / "make-certs.sh"), str(tls)], check=True, capture_output=True, timeout=60
    )
    port = _free_port()
    cfg = _render(
        "site-controller.json5",
        tmp_path / "controller.json5",
        TLS_DIR=str(tls),
        LISTEN=f"127.0.0.1:{port}",
    )
    cmds: deque[CommandRequest] = deque()
    sink = ZenohSink("pss/lab/1", str(cfg), status=lambda: "{}", commands=cmds)
    stop = threading.Event()

    def loop() -> None:  # stands in for ControllerService: telemetry and commands
        pub = TelemetryPublisher(sink, "pss/lab/1")
        i = 0
        while not stop.is_set():
            while cmds:
                r = cmds.popleft()
                r.result = {"ok": True, "mode": r.mode}
                r.done.set()
            pub.offer("telemetry/fast", {"cycle": i})
            pub.flush()
            i += 1
            time.sleep(0.05)

    th = threading.Thread(target=loop)
    th.start()
    try:
        yield tmp_path, port, cmds
    finally:
        stop.set()
        th.join()
        sink.close()


def _client(tmp_path: Path, port: int, identity: str):  # type: ignore[no-untyped-def]
    import zenoh

    cfg = _render(
        "site-client.json5",
        tmp_path / f"{identity}.json5",
        TLS_DIR=str(tmp_path / "tls"),
        CONNECT=f"127.0.0.1:{port}",
        IDENTITY=identity,
    )
    return zenoh.open(zenoh.Config.from_file(str(cfg)))


def test_client_without_certificate_cannot_connect(
    site: tuple[Path, int, deque[CommandRequest]],
) -> None:
    import zenoh

    tmp_path, port, _ = site
    cfg = {
        "mode": "client",
        "connect": {"endpoints": [f"tls/127.0.0.1:{port}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": str(tmp_path / "tls/ca.pem"),
                    "verify_name_on_connect": False,
                }
            }
        },
    }
    with pytest.raises(Exception, match=r"(?i)connect"):
        zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))
    plain = {
        "mode": "client",
        "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    with pytest.raises(Exception, match=r"(?i)connect"):
        zenoh.open(zenoh.Config.from_json5(json.dumps(plain)))


@pytest.mark.parametrize("identity, may_command", [("viewer", False), ("operator", True)])
def test_acl_telemetry_for_all_cmd_for_operators(
    site: tuple[Path, int, deque[CommandRequest]], identity: str, may_command: bool
) -> None:
    tmp_path, port, cmds = site
    client = _client(tmp_path, port, identity)
    got: list[int] = []
    sub = client.declare_subscriber("pss/lab/1/telemetry/**", lambda s: got.append(1))
    try:
        time.sleep(1.0)
        replies = list(client.get("pss/lab/1/cmd", payload=b'{"mode": "cpss"}', timeout=2.0))
        assert len(got) > 5  # telemetry flows to every authenticated client
        if may_command:
            assert replies and json.loads(replies[0].ok.payload.to_bytes())["ok"] is True
        else:
            assert replies == []  # the query never reached the controller
            assert not cmds
    finally:
        sub.undeclare()
        client.close()
