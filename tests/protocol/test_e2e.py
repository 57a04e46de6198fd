"""E2E Profile 2 counter check and the NODATA/INIT/VALID/INVALID state machine."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_py.errors import ConfigError
from protocol.e2e import (
    E2ECheck,
    E2ECheckConfig,
    E2EReceiver,
    E2EState,
    E2EStateMachine,
    E2EStatus,
    E2EWindowConfig,
    SequenceCounter,
    config_from_mapping,
)

S = E2EStatus


def test_sequence_counter_wraps_15_to_0() -> None:
    counter = SequenceCounter()
    assert [counter.next() for _ in range(18)] == [*range(16), 0, 1]
    assert counter.peek() == 2
    assert SequenceCounter(start=15).next() == 15
    with pytest.raises(ConfigError):
        SequenceCounter(start=16)


@pytest.mark.parametrize(
    ("last", "received", "verdict"),
    [
        (5, 6, S.OK),
        (15, 0, S.OK),
        (5, 5, S.REPEATED),
        (5, 7, S.OKSOMELOST),
        (5, 8, S.OKSOMELOST),
        (5, 9, S.WRONGSEQUENCE),
        (14, 1, S.OKSOMELOST),
        (5, 4, S.WRONGSEQUENCE),
    ],
)
def test_counter_verdicts_with_max_delta_3(last: int, received: int, verdict: E2EStatus) -> None:
    check = E2ECheck(E2ECheckConfig(max_delta_counter=3))
    check.last_counter = last
    assert check.check(received) is verdict


def test_first_frame_after_start() -> None:
    assert E2ECheck().check(0) is S.OK  # reference starts at 15
    assert E2ECheck().check(9) is S.WRONGSEQUENCE


def test_no_data_and_crc_errors_leave_the_reference_alone() -> None:
    check = E2ECheck()
    assert check.check(0) is S.OK
    assert check.check(None) is S.NONEWDATA
    assert check.check(7, crc_valid=False) is S.WRONGCRC
    assert check.check(None, crc_valid=False) is S.WRONGCRC  # e.g. a wrong-length frame
    assert check.check(1) is S.OK


def test_resynchronises_after_a_jump() -> None:
    check = E2ECheck()
    assert [check.check(c) for c in (0, 1, 9, 10, 10)] == [
        S.OK,
        S.OK,
        S.WRONGSEQUENCE,
        S.OK,
        S.REPEATED,
    ]
    check.reset()
    assert check.check(0) is S.OK


def test_counter_out_of_range_is_a_programming_error() -> None:
    with pytest.raises(ValueError):
        E2ECheck().check(16)


def _drive(machine: E2EStateMachine, statuses: list[E2EStatus]) -> list[E2EState]:
    return [machine.update(s) for s in statuses]


N, INI, V, X = E2EState.NODATA, E2EState.INIT, E2EState.VALID, E2EState.INVALID


def test_nodata_waits_for_a_usable_reception() -> None:
    machine = E2EStateMachine()
    assert _drive(machine, [S.NONEWDATA, S.WRONGCRC, S.NONEWDATA]) == [N, N, N]
    assert _drive(machine, [S.WRONGSEQUENCE]) == [INI]


def test_start_up_to_valid() -> None:
    # defaults: min_ok_init = 2; the reception that leaves NODATA is not counted
    assert _drive(E2EStateMachine(), [S.OK, S.OK, S.OK]) == [INI, INI, V]


def test_init_to_invalid_on_errors() -> None:
    assert _drive(E2EStateMachine(), [S.OK, S.WRONGCRC, S.WRONGCRC]) == [INI, INI, X]


def test_valid_to_invalid_when_data_stops() -> None:
    machine = E2EStateMachine()
    _drive(machine, [S.OK] * 6)
    # window 4, min_ok_valid 1: the fourth empty period leaves no ok verdict in the window
    assert _drive(machine, [S.NONEWDATA] * 4) == [V, V, V, X]


def test_valid_survives_one_crc_error_not_two() -> None:
    machine = E2EStateMachine()
    _drive(machine, [S.OK] * 6)
    assert _drive(machine, [S.WRONGCRC, S.OK, S.WRONGCRC]) == [V, V, X]


def test_repeated_and_wrong_sequence_are_neither_ok_nor_error() -> None:
    machine = E2EStateMachine()
    _drive(machine, [S.OK] * 6)
    assert _drive(machine, [S.REPEATED, S.WRONGSEQUENCE, S.REPEATED]) == [V, V, V]
    assert machine.ok_count == 1 and machine.error_count == 0
    assert _drive(machine, [S.REPEATED]) == [X]


def test_invalid_recovers_after_a_run_of_good_frames() -> None:
    machine = E2EStateMachine()
    _drive(machine, [S.OK] * 6 + [S.WRONGCRC, S.WRONGCRC])
    assert machine.state is X
    # needs min_ok_invalid = 3 ok and max_error_invalid = 0: both errors must leave the window
    assert _drive(machine, [S.OK] * 4) == [X, X, X, V]


def test_oksomelost_counts_as_ok() -> None:
    assert _drive(E2EStateMachine(), [S.OK, S.OKSOMELOST, S.OKSOMELOST]) == [INI, INI, V]


def test_reset_returns_to_nodata() -> None:
    machine = E2EStateMachine()
    _drive(machine, [S.OK] * 3)
    machine.reset()
    assert (machine.state, machine.ok_count) == (N, 0)


def test_configurable_thresholds() -> None:
    strict = E2EWindowConfig(
        window_size=3,
        min_ok_init=3,
        max_error_init=0,
        min_ok_valid=3,
        max_error_valid=0,
        min_ok_invalid=3,
        max_error_invalid=0,
    )
    machine = E2EStateMachine(strict)
    assert _drive(machine, [S.OK, S.OK, S.OK, S.OK, S.NONEWDATA]) == [INI, INI, INI, V, X]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"window_size": 0}, "window_size"),
        ({"window_size": 4, "min_ok_valid": 5}, "min_ok_valid"),
        ({"max_error_init": 4}, "max_error_init"),
        ({"min_ok_init": 0}, "min_ok_init"),
        ({"min_ok_invalid": 2.5}, "min_ok_invalid"),
    ],
)
def test_window_config_errors_name_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError) as info:
        E2EWindowConfig(**kwargs)  # type: ignore[arg-type]
    assert info.value.field == field


def test_check_config_validation() -> None:
    with pytest.raises(ConfigError, match="max_delta_counter"):
        E2ECheckConfig(max_delta_counter=0)
    with pytest.raises(ConfigError, match="max_delta_counter"):
        E2ECheckConfig(max_delta_counter=16)


def test_config_from_mapping_prefixes_field_names() -> None:
    check, window = config_from_mapping({"max_delta_counter": 2, "window_size": 6})
    assert (check.max_delta_counter, window.window_size) == (2, 6)
    with pytest.raises(ConfigError) as info:
        config_from_mapping({"window_size": -1}, prefix="controller.e2e")
    assert info.value.field == "controller.e2e.window_size"
    with pytest.raises(ConfigError) as info:
        config_from_mapping({"windowsize": 3})
    assert info.value.field == "e2e.windowsize"


def test_receiver_combines_check_and_machine() -> None:
    rx = E2EReceiver()
    results = [rx.update(c) for c in (0, 1, 2)]
    assert [r.state for r in results] == [INI, INI, V]
    assert [r.usable for r in results] == [False, False, True]
    assert rx.update(2).status is S.REPEATED and not rx.update(2).usable
    assert rx.update(None).status is S.NONEWDATA
    assert rx.update(5, crc_valid=False).status is S.WRONGCRC
    rx.reset()
    assert rx.state is N


statuses = st.lists(st.sampled_from(E2EStatus), max_size=60)


@given(statuses)
def test_counts_stay_within_the_window(history: list[E2EStatus]) -> None:
    machine = E2EStateMachine()
    for status in history:
        machine.update(status)
        assert machine.ok_count + machine.error_count <= machine.config.window_size


@given(statuses)
def test_a_clean_stream_always_ends_valid(history: list[E2EStatus]) -> None:
    """Whatever came before, window_size + 1 OK verdicts give VALID (recovery is automatic)."""
    machine = E2EStateMachine()
    for status in history:
        machine.update(status)
    for _ in range(machine.config.window_size + 1):
        machine.update(S.OK)
    assert machine.state is V


@given(statuses)
def test_a_silent_link_never_ends_valid(history: list[E2EStatus]) -> None:
    machine = E2EStateMachine()
    for status in history:
        machine.update(status)
    for _ in range(machine.config.window_size):
        machine.update(S.NONEWDATA)
    assert machine.state is not V
