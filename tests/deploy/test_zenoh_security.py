"""The site zenoh configuration on loopback: mTLS and the access-control list.

A client without a certificate cannot connect; every authenticated client ("viewer",
"operator") receives the telemetry, also through the wildcard subscriptions of
``pss monitor`` and ``pss record``; only "operator" may command; no client may publish
under ``pss/<site>/<unit>/``, declare a queryable or an alive token there (fake telemetry,
a fake ``status``). Commands name their caller by its certificate. The certificates come
from ``deploy/zenoh/make-certs.sh`` in a temporary directory; everything is on 127.0.0.1.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

from firmware_py.commands import CommandSlot
from firmware_py.telemetry import TelemetryPublisher, ZenohSink
from tests.deploy.site_support import Tls
from tests.deploy.site_support import wait as _wait

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")


@dataclass
class Site:
    tls: Tls
    sink: ZenohSink
    commands: CommandSlot
    applied: list[dict[str, Any]]


@pytest.fixture
def site(tls: Tls) -> Iterator[Site]:
    """The controller's zenoh side with a stand-in loop: telemetry at 20 Hz, commands."""
    cmds = CommandSlot()
    sink = ZenohSink(
        "pss/lab/1", str(tls.controller_config()), status=lambda: '{"real": true}', commands=cmds
    )
    stop = threading.Event()
    applied: list[dict[str, Any]] = []

    def loop() -> None:  # what ControllerService does: one command per cycle at most
        pub = TelemetryPublisher(sink, "pss/lab/1")
        i = 0
        while not stop.is_set():
            if (req := cmds.take()) is not None:
                applied.append(req.applied("apss", i))
            pub.offer("telemetry/fast", {"cycle": i, "source": "controller"})
            pub.offer("health", {"cycle": i, "source": "controller"})
            pub.flush()
            i += 1
            time.sleep(0.05)

    th = threading.Thread(target=loop)
    th.start()
    try:
        yield Site(tls, sink, cmds, applied)
    finally:
        stop.set()
        th.join()
        sink.close()


def test_client_without_certificate_cannot_connect(site: Site) -> None:
    import zenoh

    port = site.tls.port
    cfg = {
        "mode": "client",
        "connect": {"endpoints": [f"tls/127.0.0.1:{port}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": str(site.tls.root / "tls/ca.pem"),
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
    site: Site, identity: str, may_command: bool
) -> None:
    client = site.tls.client(identity)
    got: list[int] = []
    sub = client.declare_subscriber("pss/lab/1/telemetry/**", lambda s: got.append(1))
    try:
        _wait(lambda: len(got) > 5, "telemetry flows to every authenticated client")
        replies = list(client.get("pss/lab/1/cmd", payload=b'{"mode": "cpss"}', timeout=2.0))
        if may_command:
            assert replies and json.loads(replies[0].ok.payload.to_bytes())["ok"] is True
        else:
            assert replies == []  # the query never reached the controller
            assert site.commands.counters.received == 0
    finally:
        sub.undeclare()
        client.close()


@pytest.mark.parametrize("selector", ["pss/*/*/**", "pss/lab/1/**", "pss/lab/*/health"])
def test_wildcard_subscriptions_of_the_tools_receive_telemetry(site: Site, selector: str) -> None:
    """pss monitor and pss record subscribe to pss/<site>/<unit>/** (default site and unit
    '*'): the ACL must allow the subscription itself, not only the keys it matches."""
    client = site.tls.client("viewer")
    got: list[str] = []
    sub = client.declare_subscriber(selector, lambda s: got.append(str(s.key_expr)))
    try:
        _wait(lambda: len(got) >= 10, f"samples on {selector}")
    finally:
        sub.undeclare()
        client.close()


@pytest.mark.parametrize("attacker, observer", [("viewer", "operator"), ("operator", "viewer")])
def test_no_client_may_fake_telemetry_status_or_alive(
    site: Site, attacker: str, observer: str
) -> None:
    """Only the controller publishes under pss/lab/1/: a client's put, queryable or
    liveliness token there is refused by the controller's ACL and reaches nobody."""
    bad = site.tls.client(attacker)
    obs = site.tls.client(observer)
    seen: list[dict[str, Any]] = []
    at_controller: list[bytes] = []
    handles = [
        obs.declare_subscriber(
            "pss/lab/**", lambda s: seen.append(json.loads(s.payload.to_bytes()))
        ),
        site.sink.session.declare_subscriber(
            "pss/lab/**", lambda s: at_controller.append(s.payload.to_bytes())
        ),
        bad.declare_queryable(
            "pss/lab/1/status", lambda q: q.reply("pss/lab/1/status", b'{"fake": true}')
        ),
        bad.liveliness().declare_token("pss/lab/2/alive"),
    ]
    try:
        _wait(lambda: len(seen) > 2, "the observer receives the controller's telemetry")
        time.sleep(0.5)  # the attacker's declarations have had their chance to propagate
        fake = json.dumps({"cycle": -1, "source": attacker}).encode()
        for _ in range(20):
            bad.put("pss/lab/1/telemetry/fast", fake)
            bad.put("pss/lab/1/health", fake)
            time.sleep(0.02)
        n = len(seen)  # real samples sent after the fakes arrive: the fakes had their time
        _wait(lambda: len(seen) > n + 10, "telemetry after the fakes")
        status = [r.ok.payload.to_bytes() for r in obs.get("pss/lab/1/status", timeout=2.0)]
        alive = [str(r.ok.key_expr) for r in obs.liveliness().get("pss/lab/*/alive", timeout=2.0)]
    finally:
        for h in handles:
            h.undeclare()
        bad.close()
        obs.close()
    assert seen and all(p["source"] == "controller" for p in seen)  # real telemetry only
    assert fake not in at_controller
    assert status == [b'{"real": true}']  # the fake status queryable was not declared
    assert alive == ["pss/lab/1/alive"]  # nor the fake alive token


def test_commands_name_their_caller_by_certificate(site: Site) -> None:
    import zenoh

    op = site.tls.client("operator")
    links = site.sink.session.info.links
    try:
        _wait(lambda: len(list(links())) == 1, "the operator's link")
        r1 = list(
            op.get(
                "pss/lab/1/cmd",
                payload=b'{"mode": "cpss"}',
                source_info=zenoh.SourceInfo(op.id, 0),
                timeout=3.0,
            )
        )
        r2 = list(op.get("pss/lab/1/cmd", payload=b'{"mode": "off"}', timeout=3.0))
        viewer = site.tls.client("viewer")
        try:
            _wait(lambda: len(list(links())) == 2, "the viewer's link")
            r3 = list(op.get("pss/lab/1/cmd", payload=b'{"mode": "apss"}', timeout=3.0))
        finally:
            viewer.close()
    finally:
        op.close()
    callers = [json.loads(r[0].ok.payload.to_bytes())["caller"] for r in (r1, r2, r3)]
    # with source_info: its link's certificate; without: the only certificate connected,
    # else what is known
    assert callers == ["operator", "operator", "unknown (one of operator, viewer)"]
    assert [e["caller"] for e in site.applied] == callers
    assert all(e["utc"].endswith("Z") and e["event"] == "command" for e in site.applied)


def _pss(*args: str, **kw: Any) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "firmware_py.cli", *args], text=True, **kw)


@pytest.mark.slow
def test_record_monitor_and_command_end_to_end_on_a_tls_site(tls: Tls, tmp_path: Path) -> None:
    """A real `pss controller` with the site configuration; `pss record` and `pss monitor`
    as a viewer receive its telemetry; `pss command` as the operator changes the mode, and
    the command is logged and on `events` with the certificate's name and the UTC time."""
    (tmp_path / "ctl.yaml").write_text(
        yaml.safe_dump(
            {
                "bus": {"interface": "virtual", "channel": "tls-e2e"},
                "unit": 1,
                "telemetry": {
                    "enabled": True,
                    "site": "lab",
                    "config_file": str(tls.controller_config()),
                },
            }
        )
    )
    viewer, operator = tls.client_config("viewer"), tls.client_config("operator")
    log = (tmp_path / "ctl.log").open("w")
    procs: list[subprocess.Popen[str]] = []
    try:
        ctl = _pss("controller", "--config", str(tmp_path / "ctl.yaml"), stderr=log)
        procs.append(ctl)
        deadline = time.monotonic() + 60.0
        while True:  # the controller is up when its alive token can be seen
            assert ctl.poll() is None, (tmp_path / "ctl.log").read_text()
            assert time.monotonic() < deadline, "the controller's alive token never came"
            try:
                probe = tls.client("viewer")
            except Exception:  # not listening yet
                time.sleep(0.2)
                continue
            try:
                if list(probe.liveliness().get("pss/lab/1/alive", timeout=1.0)):
                    break
            finally:
                probe.close()
        rec = _pss(
            "record", "--config", str(viewer), "--site", "lab", "--unit", "1",
            "--out", str(tmp_path / "rec.jsonl"),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        )  # fmt: skip
        mon = _pss(
            "monitor", "--config", str(viewer), "--duration", "5",
            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            env={**os.environ, "COLUMNS": "200"},  # the whole table, not truncated cells
        )  # fmt: skip
        procs += [rec, mon]
        out = tmp_path / "rec.jsonl"
        _wait(lambda: out.exists() and out.stat().st_size > 0, "pss record receives", 60.0)
        cmd = subprocess.run(
            [sys.executable, "-m", "firmware_py.cli", "command", "--config", str(operator),
             "--site", "lab", "--unit", "1", "--mode", "cpss"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        refused = subprocess.run(
            [sys.executable, "-m", "firmware_py.cli", "command", "--config", str(viewer),
             "--site", "lab", "--unit", "1", "--mode", "off", "--timeout", "1"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        _wait(lambda: '"command"' in out.read_text(), "the command event recorded", 60.0)
        # the two commands take about a second, i.e. about 20 fast samples: the recording ran
        # on until it held 20 (it once held 18 when stopped right after the event)
        _wait(
            lambda: out.read_text().count('"pss/lab/1/telemetry/fast"') >= 20,
            "20 fast samples recorded",
            60.0,
        )
        rec.send_signal(signal.SIGINT)  # pss record stops on Ctrl-C and closes its file
        rec_out, rec_err = rec.communicate(timeout=60)
        mon_out, mon_err = mon.communicate(timeout=60)
        ctl.terminate()
        assert ctl.wait(30) == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(5)
        log.close()
    assert cmd.returncode == 0, cmd.stderr
    answer = json.loads(cmd.stdout)
    assert answer["ok"] and answer["mode"] == "cpss" and answer["caller"] == "operator"
    assert refused.returncode == 2 and "no answer" in refused.stderr  # viewers may not command
    assert rec.returncode == 0, rec_err
    lines = [json.loads(x) for x in (tmp_path / "rec.jsonl").read_text().splitlines()]
    fast = [x for x in lines if x["key"] == "pss/lab/1/telemetry/fast"]
    assert len(fast) >= 20, f"{len(fast)} fast samples; {rec_out}"
    assert any(x["key"] == "pss/lab/1/health" for x in lines)
    events = [x["payload"] for x in lines if x["key"] == "pss/lab/1/events"]
    (ev,) = [e for e in events if e.get("event") == "command"]
    assert ev["caller"] == "operator" and ev["mode"] == "cpss" and ev["utc"].endswith("Z")
    assert mon.returncode == 0, mon_err
    assert "lab/1" in mon_out and "alive" in mon_out and "failsafe" in mon_out.lower(), mon_out
    assert "operator command from operator: mode apss -> cpss" in (tmp_path / "ctl.log").read_text()
