"""The telemetry publisher: bounded, never blocking, never raising; the zenoh sink on loopback."""

from __future__ import annotations

import cmath
import json
import math
import socket
import time

import pytest

from firmware_py.telemetry import MemorySink, TelemetryPublisher, ZenohSink, dominant_mode


def test_bounded_queue_drops_and_counts() -> None:
    sink = MemorySink()
    pub = TelemetryPublisher(sink, "pss/s/1", queue_max=10, max_per_flush=4)
    for i in range(25):
        pub.offer("telemetry/fast", {"i": i})
    assert pub.counters.dropped == 15 and pub.counters.offered == 25
    assert pub.flush() == 4 and len(sink.items) == 4
    while pub.flush():
        pass
    assert [p["i"] for p in sink.on("fast")] == list(range(10))


def test_non_finite_values_become_null() -> None:
    sink = MemorySink()
    pub = TelemetryPublisher(sink, "pss/s/1")
    pub.offer("telemetry/ident", {"alpha": math.nan, "x": [1.0, math.inf]})
    pub.flush()
    assert sink.items[0][1] == {"alpha": None, "x": [1.0, None]}


def test_dominant_mode_of_a_known_plant() -> None:
    h, f, zeta = 0.05, 1.4, 0.05
    wn = 2 * math.pi * f
    z = cmath.exp(complex(-zeta * wn, wn * math.sqrt(1 - zeta**2)) * h)
    # (z − p)(z − p̄)(z − 0.8) = z³ + a1 z² + a2 z + a3
    a1 = -(2 * z.real + 0.8)
    a2 = abs(z) ** 2 + 1.6 * z.real
    a3 = -0.8 * abs(z) ** 2
    fhz, zz = dominant_mode((a1, a2, a3), h)
    # the damped frequency ω_d/2π and ζ
    assert fhz == pytest.approx(f * math.sqrt(1 - zeta**2), rel=1e-9)
    assert zz == pytest.approx(zeta, rel=1e-9)
    assert all(math.isnan(v) for v in dominant_mode((0.0, 0.0, 0.0), h))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_zenoh_sink_on_loopback_publishes_answers_status_and_is_alive() -> None:
    import zenoh

    port = _free_port()
    cfg = {
        "mode": "peer",
        "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    sink = ZenohSink("pss/t/7", cfg, status=lambda: json.dumps({"state": "active"}))
    client_cfg = {
        "mode": "client",
        "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    client = zenoh.open(zenoh.Config.from_json5(json.dumps(client_cfg)))
    got: list[dict[str, object]] = []
    sub = client.declare_subscriber(
        "pss/t/7/telemetry/**", lambda s: got.append(json.loads(s.payload.to_bytes()))
    )
    try:
        pub = TelemetryPublisher(sink, "pss/t/7")
        deadline = time.monotonic() + 30.0
        while not got:  # until the subscription has reached the peer (not a fixed sleep)
            assert time.monotonic() < deadline, "the subscriber never got a sample"
            pub.offer("telemetry/probe", {"cycle": -1})
            pub.flush()
            time.sleep(0.05)
        for i in range(50):
            pub.offer("telemetry/fast", {"cycle": i})
            pub.flush()
            time.sleep(0.005)
        deadline = time.monotonic() + 30.0
        fast = [g["cycle"] for g in got if g["cycle"] >= 0]  # not the probes
        while len(fast) < 50 and time.monotonic() < deadline:
            time.sleep(0.05)
            fast = [g["cycle"] for g in got if g["cycle"] >= 0]
        assert fast == list(range(50))
        replies = list(client.get("pss/t/7/status"))
        assert json.loads(replies[0].ok.payload.to_bytes()) == {"state": "active"}
        alive = list(client.liveliness().get("pss/t/7/alive"))
        assert alive and alive[0].ok is not None
    finally:
        sub.undeclare()
        client.close()
        sink.close()


def test_parse_command_validates() -> None:
    from firmware_py.commands import CommandError
    from firmware_py.telemetry import parse_command

    assert parse_command(b'{"mode": "cpss"}') == "cpss"
    for bad, why in (
        (None, "empty"),
        (b"", "empty"),
        (b"not json", "not JSON"),
        (b'{"mode": "turbo"}', "mode must be one of"),
        (b'{"mode": "apss", "x": 1}', "exactly"),
        (b"[1]", "exactly"),
        (b'{"mode": "off"' + b" " * 2000 + b"}", "at most 1024"),
        (b'{"mode": [[["off"]]]}', "nested deeper than 2"),
        (b"[" * 5000, "at most 1024"),
        (b'{"mode": "off", "mode": "apss"}', "duplicate key"),
        (b'{"mode": "\xff"}', "not UTF-8"),
        (b'{"mode": NaN}', "NaN is not allowed"),
        (b'{"mode": ["off"]}', "mode must be one of"),
    ):
        with pytest.raises(CommandError, match=why):
            parse_command(bad)
    # brackets inside strings do not count as nesting
    with pytest.raises(CommandError, match="mode must be one of"):
        parse_command(b'{"mode": "[[[[\\\\"}')


def test_a_command_is_either_applied_or_dropped_never_both() -> None:
    """The loop's claim and the replier's cancel race for one token; past the deadline the
    loop drops the command itself."""
    from firmware_py.commands import CommandRequest, CommandSlot

    slot = CommandSlot()
    a = CommandRequest("off")
    assert slot.submit(a) and slot
    assert not slot.submit(CommandRequest("cpss"))  # one pending at most
    assert slot.take() is a and not a.cancel()  # the loop won: too late to drop
    event = a.applied("apss", 7)
    assert a.done.is_set() and a.result["ok"] and event["cycle"] == 7 and "utc" in event
    assert not slot and slot.take() is None
    b = CommandRequest("cpss")
    assert slot.submit(b) and b.cancel()  # the deadline came first
    assert slot.take() is None and b.outcome == "expired" and b.done.is_set()
    c = CommandRequest("cpss", deadline_s=0.0)
    assert slot.submit(c) and slot.take() is None  # past its deadline: dropped by the loop
    assert c.outcome == "expired" and not c.cancel()


def test_cmd_queryable_over_zenoh() -> None:
    """A valid command is handed to the loop and answered with its result; an invalid one
    gets an error reply and hands over nothing."""
    import threading

    import zenoh

    from firmware_py.commands import CommandSlot

    port = _free_port()
    scouting = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}
    cmds = CommandSlot()
    sink = ZenohSink(
        "pss/t/8",
        {"mode": "peer", "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]}, "scouting": scouting},
        commands=cmds,
    )
    client = zenoh.open(
        zenoh.Config.from_json5(
            json.dumps(
                {
                    "mode": "client",
                    "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
                    "scouting": scouting,
                }
            )
        )
    )
    stop = threading.Event()

    def fake_loop() -> None:  # what ControllerService does once per cycle
        cycle = 0
        while not stop.is_set():
            if (r := cmds.take()) is not None:
                r.applied("apss", cycle)
            cycle += 1
            time.sleep(0.05)

    th = threading.Thread(target=fake_loop)
    th.start()
    try:
        deadline = time.monotonic() + 30.0
        while not (ok := list(client.get("pss/t/8/cmd", payload=b'{"mode": "cpss"}'))):
            assert time.monotonic() < deadline, "the cmd queryable never answered"
        res = json.loads(ok[0].ok.payload.to_bytes())
        assert res["ok"] is True and (res["mode"], res["previous"]) == ("cpss", "apss")
        assert res["caller"] == "unknown (no certificate)" and res["utc"].endswith("Z")
        bad = list(client.get("pss/t/8/cmd", payload=b'{"mode": "warp"}'))
        err = json.loads(bad[0].err.payload.to_bytes())
        assert err["ok"] is False and "mode must be one of" in err["error"]
        c = cmds.counters
        assert (c.received, c.invalid, c.applied) == (2, 1, 1)
    finally:
        stop.set()
        th.join()
        client.close()
        sink.close()


def test_pss_plot_writes_png_and_skips_bad_lines(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from firmware_py.cli import main

    rec = tmp_path / "r.jsonl"
    lines = [
        json.dumps(
            {
                "key": "pss/s/1/telemetry/fast",
                "t_rx_ns": 0,
                "payload": {
                    "cycle": i,
                    "t_ns": i * 50_000_000,
                    "y": 0.01 * i,
                    "vs": 0.0,
                    "mode": "APSS",
                    "state": "active",
                },
            }
        )
        for i in range(40)
    ]
    lines.insert(3, "not json")
    rec.write_text("\n".join(lines) + "\n")
    assert main(["plot", str(rec), "--out", str(tmp_path / "png")]) == 0
    assert (tmp_path / "png" / "s-1.png").stat().st_size > 5_000
    (tmp_path / "empty.jsonl").write_text("garbage\n")
    assert main(["plot", str(tmp_path / "empty.jsonl")]) == 2
