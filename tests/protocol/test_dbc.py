"""The DBC itself: strict load, ID scheme, per-unit consistency, Data IDs, dump round trip."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cantools
import pytest

from protocol.dbc import DBC_PATH, FIELD_SIGNALS, PssDatabase
from protocol.errors import DatabaseError, ProtocolError, UnknownFrameError
from protocol.frames import FrameKind

BASES = {FrameKind.PSS_INPUT: 0x100, FrameKind.AVR_PSS_CMD: 0x110, FrameKind.PSS_STATUS: 0x300}
CODES = {FrameKind.PSS_INPUT: 0x10, FrameKind.AVR_PSS_CMD: 0x20, FrameKind.PSS_STATUS: 0x30}
UNITS = range(1, 16)


def _load(path: Path = DBC_PATH) -> cantools.database.can.Database:
    db = cantools.database.load_file(str(path), strict=True)
    assert isinstance(db, cantools.database.can.Database)
    return db


def test_strict_load() -> None:
    db = _load()
    assert len(db.messages) == 3 * len(UNITS)
    assert {m.length for m in db.messages} == {8}
    assert not any(m.is_extended_frame for m in db.messages)


def test_id_scheme_is_base_plus_unit() -> None:
    pdb = PssDatabase()
    assert pdb.units == tuple(UNITS)
    for kind, base in BASES.items():
        for unit in UNITS:
            spec = pdb.spec(kind, unit)
            assert spec.frame_id == base + unit
            assert spec.name == f"{kind.value}_U{unit:02d}"
            assert pdb.lookup(base + unit) is spec


def test_cycle_times_and_senders() -> None:
    db = _load()
    for msg in db.messages:
        if msg.name.startswith("PSS_STATUS"):
            assert (msg.cycle_time, msg.senders) == (1000, ["PSS"])
        elif msg.name.startswith("AVR_PSS_CMD"):
            assert (msg.cycle_time, msg.senders) == (50, ["PSS"])
        else:
            assert (msg.cycle_time, msg.senders) == (5, ["PLANT"])


def test_cycle_times_are_what_is_sent() -> None:
    """GenMsgCycleTime is the period the senders use by default: the plant's measurement
    rate (PSS_INPUT), the service's rate (AVR_PSS_CMD) and status period (PSS_STATUS)."""
    from firmware_py.service.config import service_config_from_mapping

    svc = service_config_from_mapping({"bus": {"interface": "virtual"}})
    want = {
        "AVR_PSS_CMD": round(1000 / svc.rate_hz),
        "PSS_STATUS": round(1000 * svc.status_period_s),
    }
    try:
        from sim_hil.hil.plant_main import plant_config_from_mapping
    except ImportError:  # pragma: no cover - a board install without the plant emulator
        pass
    else:
        want["PSS_INPUT"] = round(1000 / plant_config_from_mapping({}).run.measurement_rate_hz)
    for msg in _load().messages:
        kind = msg.name.rsplit("_U", 1)[0]
        if kind in want:
            assert msg.cycle_time == want[kind], msg.name


def _layout(msg: Any) -> list[tuple[Any, ...]]:
    return [
        (
            s.name,
            s.start,
            s.length,
            s.byte_order,
            s.is_signed,
            s.scale,
            s.offset,
            s.minimum,
            s.maximum,
            s.unit,
            dict(s.choices or {}),
            tuple(s.receivers),
            s.comment,
        )
        for s in msg.signals
    ]


def test_every_unit_has_the_layout_of_unit_1() -> None:
    pdb = PssDatabase()
    for kind in FrameKind:
        reference = _layout(pdb.spec(kind, 1).message)
        for unit in UNITS:
            assert _layout(pdb.spec(kind, unit).message) == reference, (kind, unit)


def test_data_ids_follow_the_documented_rule() -> None:
    pdb = PssDatabase()
    for kind in FrameKind:
        for unit in UNITS:
            expected = tuple((CODES[kind] + unit + 17 * c) % 256 for c in range(16))
            assert pdb.spec(kind, unit).data_ids == expected


def test_data_ids_differ_between_messages_for_every_counter() -> None:
    specs = PssDatabase().specs
    for counter in range(16):
        ids = [s.data_ids[counter] for s in specs]
        assert len(set(ids)) == len(ids), counter


def test_codec_field_table_matches_dbc_signals() -> None:
    pdb = PssDatabase()
    for kind, table in FIELD_SIGNALS.items():
        names = {s.name for s in pdb.spec(kind, 1).message.signals}
        assert names == {"E2E_CRC", "E2E_Counter"} | {sig for _, sig, _, _ in table}


def _comparable(db: Any) -> list[tuple[Any, ...]]:
    return [
        (
            m.name,
            m.frame_id,
            m.is_extended_frame,
            m.length,
            m.cycle_time,
            tuple(m.senders),
            m.comment,
            {k: a.value for k, a in m.dbc.attributes.items()},
            _layout(m),
        )
        for m in db.messages
    ]


def test_load_dump_reload_round_trip(tmp_path: Path) -> None:
    original = _load()
    dumped = tmp_path / "dumped.dbc"
    cantools.database.dump_file(original, str(dumped))
    reloaded = _load(dumped)
    assert _comparable(reloaded) == _comparable(original)
    assert [n.name for n in reloaded.nodes] == [n.name for n in original.nodes]
    # the codec accepts the dumped file and reads the same contract from it
    again = PssDatabase(dumped)
    assert [(s.kind, s.unit, s.frame_id, s.data_ids, s.signals) for s in again.specs] == [
        (s.kind, s.unit, s.frame_id, s.data_ids, s.signals) for s in PssDatabase().specs
    ]


def test_unknown_lookups_raise_typed_errors() -> None:
    pdb = PssDatabase()
    with pytest.raises(UnknownFrameError):
        pdb.spec(FrameKind.PSS_INPUT, 16)
    with pytest.raises(UnknownFrameError):
        pdb.lookup(0x100)
    with pytest.raises(UnknownFrameError):
        pdb.lookup(0x101, is_extended_id=True)


BROKEN = [
    pytest.param(
        'VAL_ 257 DeltaP -32768 "INVALID" ;',
        'VAL_ 257 DeltaP -32768 "NA" ;',
        "INVALID",
        id="analog-without-INVALID",
    ),
    pytest.param(
        'VAL_ 273 Mode 0 "OFF" 1 "CPSS" 2 "APSS" 3 "FAILSAFE" ;',
        'VAL_ 273 Mode 0 "OFF" 1 "CPSS" 2 "APSS" 3 "SAFE" ;',
        "PssMode",
        id="enum-table-differs",
    ),
    pytest.param(
        'BA_ "E2EDataIDs" BO_ 257 "17,',
        'BA_ "E2EDataIDs" BO_ 257 "999,',
        "E2EDataIDs",
        id="data-id-out-of-byte",
    ),
    pytest.param(
        'BA_ "PssUnit" BO_ 258 2;', 'BA_ "PssUnit" BO_ 258 1;', "second", id="duplicate-unit"
    ),
    pytest.param(
        # PSS_INPUT has no spare bit since CmdEcho (pss.dbc 1.1): add one to AVR_PSS_CMD
        ' SG_ FlagRamping : 39|1@1+ (1,0) [0|1] "" AVR\n',
        ' SG_ FlagRamping : 39|1@1+ (1,0) [0|1] "" AVR\n SG_ Extra : 40|8@1+ (1,0) '
        '[0|255] "" AVR\n',
        "differ",
        id="extra-signal",
    ),
    pytest.param(
        "SG_ Vt : 48|16@1+ (0.0001,0) [0|2]",
        "SG_ Vt : 48|16@1+ (0.0003,0) [0|2]",
        "LSB",
        id="limit-not-whole-lsb",
    ),
]


@pytest.mark.parametrize(("old", "new", "message"), BROKEN)
def test_contract_violations_are_database_errors(
    tmp_path: Path, old: str, new: str, message: str
) -> None:
    text = DBC_PATH.read_text()
    assert old in text
    broken = tmp_path / "broken.dbc"
    broken.write_text(text.replace(old, new, 1))
    with pytest.raises(DatabaseError, match=message):
        PssDatabase(broken)


def test_unreadable_file_is_a_database_error(tmp_path: Path) -> None:
    with pytest.raises(DatabaseError):
        PssDatabase(tmp_path / "missing.dbc")
    garbage = tmp_path / "garbage.dbc"
    garbage.write_text("BO_ this is not a dbc")
    with pytest.raises(ProtocolError):
        PssDatabase(garbage)
