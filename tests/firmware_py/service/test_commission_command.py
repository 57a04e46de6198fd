"""The operator's commissioning dither: ``{"commission": "on"|"off"}`` from the command path
into the loop (docs/runbook.md, "Commissioning the identifier")."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import pytest

from firmware_py.commands import CommandError, CommandRequest, parse_command_fields, parse_request
from firmware_py.config import OutputMode
from firmware_py.controller import Status
from firmware_py.telemetry import ZenohSink
from tests.firmware_py.service.conftest import Rig
from tests.firmware_py.service.test_command_path import (  # noqa: F401
    Replies,
    _cycle_in_background,
    _get,
    zenoh_pair,
)


def test_parse_request_takes_modes_and_commissioning() -> None:
    assert parse_request(b'{"commission": "on", "reason": "test 7"}') == (
        "commission",
        "on",
        "test 7",
    )
    assert parse_request(b'{"mode": "cpss"}') == ("mode", "cpss", "")
    assert parse_command_fields(b'{"mode": "off"}') == ("off", "")
    for bad, words in (
        (b'{"commission": "yes"}', "commission must be one of"),
        (b'{"commission": true}', "commission must be one of"),
        (b'{"mode": "cpss", "commission": "on"}', "exactly"),
        (b'{"dither": "on"}', "exactly"),
    ):
        with pytest.raises(CommandError, match=words):
            parse_request(bad)
    with pytest.raises(CommandError, match="exactly"):
        parse_command_fields(b'{"commission": "on"}')  # the mode-only parser refuses it


def _command(rig: Rig, req: CommandRequest) -> dict[str, Any]:
    assert rig.service.commands.submit(req)
    rig.cycle()
    assert req.done.is_set()
    return req.result


def _dither_steps(rig: Rig, n: int, free: bool = False) -> list[float]:
    """Run ``n`` cycles; the output minus the CPSS's in those that carry the DITHER flag
    (with ``free`` only those the rate limit did not touch: a PRBS flip of 2 × 0.05 pu plus
    the CPSS's own change can exceed the 0.1 pu per period of the 2 pu/s limit)."""
    out = []
    for _ in range(n):
        rig.cycle()
        r = rig.service.last_result
        assert r is not None
        if r.flags & Status.DITHER and not (free and r.flags & Status.RATE_LIMITED):
            out.append(r.u - r.u_cpss)
    return out


def test_dither_on_in_cpss_mode_adds_the_prbs_and_off_removes_it(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig()
    rig.cycles(40)
    assert _command(rig, CommandRequest("cpss", caller="test"))["ok"]
    rig.cycles(5)
    res = _command(rig, CommandRequest("", caller="test", reason="site test", commission=True))
    assert res["ok"] and (res["commission"], res["previous"]) == ("on", "off"), res
    amp = rig.service.config.controller.commissioning.dither_amplitude
    assert res["amplitude_pu"] == amp
    d = _dither_steps(rig, 40, free=True)
    assert len(d) >= 30  # every cycle is dithered; most are not rate limited
    assert all(abs(abs(x) - amp) < 1e-9 for x in d), d  # ±amplitude on top of the CPSS
    assert {round(x / amp) for x in d} == {-1, 1}  # a PRBS, not a constant
    assert rig.service.report()["commissioning"] == {
        "dither": True,
        "left_s": pytest.approx(rig.service.config.controller.commissioning.max_s - 2.0),
    }
    res = _command(rig, CommandRequest("", caller="test", commission=False))
    assert res["ok"] and (res["commission"], res["previous"]) == ("off", "on")
    assert _dither_steps(rig, 10) == []
    events = [e for e in rig.service.events if e.get("event") == "command"]
    assert [e.get("commission") for e in events[-2:]] == ["on", "off"]


def test_dither_is_refused_in_apss_mode(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(40)
    assert rig.service.controller.mode is OutputMode.APSS
    req = CommandRequest("", caller="test", commission=True)
    res = _command(rig, req)
    assert req.outcome == "refused" and not res["ok"] and "cpss" in res["error"], res
    assert not rig.service.controller.commissioning
    assert _dither_steps(rig, 10) == []


def test_a_change_to_apss_ends_the_dither(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(40)
    _command(rig, CommandRequest("off", caller="test"))
    assert _command(rig, CommandRequest("", caller="test", commission=True))["ok"]
    assert len(_dither_steps(rig, 5)) == 5
    res = _command(rig, CommandRequest("apss", caller="test"))
    assert res["ok"] and res["commission"] == "off", res  # the answer says the dither ended
    assert not rig.service.controller.commissioning
    assert _dither_steps(rig, 10) == []
    assert rig.service.report()["commissioning"] == {"dither": False, "left_s": None}


def test_the_dither_stops_by_itself_after_max_s(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(controller={"commissioning": {"max_s": 1.0}})
    rig.cycles(40)
    _command(rig, CommandRequest("cpss", caller="test"))
    assert _command(rig, CommandRequest("", caller="test", commission=True))["ok"]
    d = _dither_steps(rig, 40)  # 2 s at 20 Hz
    assert len(d) == 19, len(d)  # 20 periods of 1 s, the command's own cycle included
    assert not rig.service.controller.commissioning
    (ev,) = [e for e in rig.service.events if e.get("event") == "commission"]
    assert ev["commission"] == "off" and "max_s" in ev["why"]
    assert rig.service.controller.mode is OutputMode.CPSS  # the mode stays


def test_commissioning_over_zenoh_is_answered_and_never_persisted(
    make_rig: Callable[..., Rig],
    zenoh_pair: Callable[..., tuple[ZenohSink, Any]],  # noqa: F811
) -> None:
    rig = make_rig()
    rig.cycles(5)
    persisted: list[dict[str, Any]] = []
    rig.service.commands.persist = persisted.append
    _, client = zenoh_pair(rig.service)
    replies = Replies()
    stop = threading.Event()
    th = _cycle_in_background(rig, stop)
    try:
        _get(client, b'{"commission": "on"}', replies, 0)  # in apss: refused
        assert replies.wait_for(1, 10.0) == 1
        _get(client, b'{"mode": "cpss"}', replies, 1)
        assert replies.wait_for(2, 10.0) == 2
        _get(client, b'{"commission": "on", "reason": "site test"}', replies, 2)
        assert replies.wait_for(3, 10.0) == 3
    finally:
        stop.set()
        th.join()
    ((ok0, body0),) = replies.by_query[0]
    assert not ok0 and "cpss" in body0["error"], body0
    ((ok2, body2),) = replies.by_query[2]
    assert ok2 and body2["commission"] == "on" and "persisted" not in body2, body2
    assert [p["mode"] for p in persisted] == ["cpss"]  # the mode, not the dither
    c = rig.service.commands.counters
    assert (c.received, c.refused, c.applied) == (3, 1, 2)
    assert rig.service.controller.commissioning
