"""The HIL plant process in-process: virtual bus, injected clock."""

from __future__ import annotations

from collections.abc import Iterator

import can
import pytest

from protocol.codec import default_codec
from protocol.e2e import SequenceCounter
from protocol.frames import AvrPssCmd, FrameKind, PssInput, PssMode
from sim_hil.hil.plant import HilPlant, PlantRunConfig
from sim_hil.scenarios import scenario_from_mapping

SC = {
    "name": "hil-test",
    "system": "smib",
    "operating_point": {"P": 0.97, "pf": 0.97},
    "duration_s": 2.0,
    "events": [{"t": 0.5, "kind": "torque_step", "delta": 0.05}],
}


class FakeTime:
    def __init__(self) -> None:
        self.ns = 1_000_000_000
        self.hooks: list = []

    def clock(self) -> int:
        return self.ns

    def sleep(self, s: float) -> None:
        self.ns += round(s * 1e9)
        for h in self.hooks:
            h()


@pytest.fixture
def buses() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    ch = f"hil-{id(object())}"
    plant_bus = can.Bus(interface="virtual", channel=ch)
    ctl_bus = can.Bus(interface="virtual", channel=ch)
    yield plant_bus, ctl_bus
    ctl_bus.shutdown()
    plant_bus.shutdown()


def test_measurements_at_20_hz_and_commands_applied(buses: tuple[can.BusABC, can.BusABC]) -> None:
    plant_bus, ctl_bus = buses
    ft = FakeTime()
    codec = default_codec()
    counter = SequenceCounter()
    received: list[PssInput] = []
    plant = HilPlant(
        scenario_from_mapping(SC),
        plant_bus,
        PlantRunConfig(measurement_rate_hz=20.0),
        codec,
        clock_ns=ft.clock,
        sleep=ft.sleep,
    )

    def controller() -> None:  # answers every measurement with Vs = 0.01
        while (msg := ctl_bus.recv(timeout=0)) is not None:
            f = codec.decode(msg)
            if f.kind is FrameKind.PSS_INPUT:
                assert isinstance(f.value, PssInput)
                received.append(f.value)
                ctl_bus.send(
                    codec.encode(AvrPssCmd(0.01, PssMode.APSS), unit=1, counter=counter.next())
                )

    ft.hooks.append(controller)
    plant.run()
    plant.close()
    assert plant.stats["frames_sent"] == 41  # t = 0, 0.05, …, 2.0
    assert len(received) == 40  # the last one is sent after the controller's last look
    vs = plant.capture.columns["G1.vs_applied"]
    assert max(vs) == pytest.approx(0.01, abs=2e-5)
    assert plant.capture.columns["G1.e2e_valid"][-1] == 1.0
    assert max(abs(v.delta_p) for v in received) > 1e-3  # the torque step moved ΔP


def test_stale_commands_give_zero_within_three_periods(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    plant_bus, ctl_bus = buses
    ft = FakeTime()
    codec = default_codec()
    counter = SequenceCounter()
    state = {"n": 0}
    plant = HilPlant(
        scenario_from_mapping({**SC, "events": []}),
        plant_bus,
        PlantRunConfig(measurement_rate_hz=20.0),
        codec,
        clock_ns=ft.clock,
        sleep=ft.sleep,
    )

    def controller() -> None:
        while (msg := ctl_bus.recv(timeout=0)) is not None:
            if codec.decode(msg).kind is FrameKind.PSS_INPUT:
                state["n"] += 1
                if state["n"] <= 20:  # commands stop after 1 s
                    ctl_bus.send(
                        codec.encode(AvrPssCmd(0.02, PssMode.APSS), unit=1, counter=counter.next())
                    )

    ft.hooks.append(controller)
    plant.run()
    plant.close()
    vs = plant.capture.columns["G1.vs_applied"]
    last_on = max(i for i, v in enumerate(vs) if v != 0.0)
    assert 19 <= last_on <= 19 + 3  # zero within 3 periods of the last command


def test_repeated_command_is_not_acted_on(buses: tuple[can.BusABC, can.BusABC]) -> None:
    plant_bus, ctl_bus = buses
    ft = FakeTime()
    codec = default_codec()
    state = {"n": 0}
    plant = HilPlant(
        scenario_from_mapping({**SC, "events": []}),
        plant_bus,
        PlantRunConfig(measurement_rate_hz=20.0),
        codec,
        clock_ns=ft.clock,
        sleep=ft.sleep,
    )

    def controller() -> None:  # counters 0, 1, 2, … then stuck at the same counter
        while (msg := ctl_bus.recv(timeout=0)) is not None:
            if codec.decode(msg).kind is FrameKind.PSS_INPUT:
                state["n"] += 1
                c = min(state["n"], 10) % 16
                ctl_bus.send(codec.encode(AvrPssCmd(0.03, PssMode.APSS), unit=1, counter=c))

    ft.hooks.append(controller)
    plant.run()
    plant.close()
    vs = plant.capture.columns["G1.vs_applied"]
    assert vs[-1] == 0.0  # the repeats did not refresh the command
    assert plant.avr["G1"].counters.get("REPEATED", 0) > 10


def test_command_timing_classifies_arrivals_against_the_sampling_instants(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    plant_bus, _ = buses
    plant = HilPlant(scenario_from_mapping(SC), plant_bus, PlantRunConfig())
    assert plant.command_timing()["commands"] == 0
    t0 = 10_000_000_000
    plant._run_t0_ns = t0
    # 20 Hz controller, 200 Hz plant: a command 3 ms after its sample is in time, 6 ms is late
    plant._arrivals[:] = [("G1", t0 - 1_000_000)] + [
        ("G1", t0 + k * 50_000_000 + d)
        for k, d in enumerate([3_000_000] * 8 + [6_000_000, 49_000_000])
    ]
    ct = plant.command_timing()
    assert ct["commands"] == 10 and ct["late"] == 2  # the one before t0 is not counted
    assert ct["phase_ms"]["p50"] == 3.0 and ct["phase_ms"]["max"] == 49.0
    assert ct["per_unit"]["G1"]["commands"] == 10 and ct["per_unit"]["G1"]["late"] == 2


def test_real_sleep_waits_in_recv_and_stamps_commands_on_arrival(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    """With the real sleep, a command is handled when it arrives, not at the deadline: its
    stamp lies nearer its sending than the deadline (a ratio, not a wall-clock bound)."""
    import threading
    import time

    plant_bus, ctl_bus = buses
    plant = HilPlant(scenario_from_mapping(SC), plant_bus, PlantRunConfig())
    codec = default_codec()
    sent: list[int] = []

    def controller() -> None:
        time.sleep(0.01)
        sent.append(time.monotonic_ns())
        ctl_bus.send(codec.encode(AvrPssCmd(0.01, PssMode.APSS), unit=1, counter=0))

    th = threading.Thread(target=controller)
    start = time.monotonic_ns()
    th.start()
    deadline = start + 500_000_000
    plant._wait_until(deadline)
    th.join()
    assert time.monotonic_ns() >= deadline  # the wait still lasts to the deadline
    assert len(plant._arrivals) == 1
    stamp = plant._arrivals[0][1]
    assert 0 <= stamp - sent[0] < (deadline - sent[0]) / 2
    assert sum(plant.avr["G1"].counters.values()) == 1  # through the AVR-side checks


class _LinkDown(can.BusABC):
    """A bus whose link goes down: every receive and send fails as SocketCAN's do
    (``ENETDOWN``, wrapped by python-can)."""

    def __init__(self) -> None:
        super().__init__(channel="down")
        self.down = False

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.down:
            raise can.CanOperationError("Error receiving: Network is down", 100)
        return None, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.down:
            raise can.CanOperationError("Failed to transmit: Network is down", 100)


def test_the_plant_runs_through_a_link_that_is_down() -> None:
    """The receive that fails in the drain after each plant step (not only the one in
    the wait) is counted and the run goes on: the plant process died on it in the vcan
    fault test (`ip link set vcan0 down`, 2026-12-23)."""
    ft = FakeTime()
    bus = _LinkDown()
    plant = HilPlant(
        scenario_from_mapping(SC), bus, PlantRunConfig(), clock_ns=ft.clock, sleep=ft.sleep
    )
    ft.hooks.append(lambda: setattr(bus, "down", ft.ns >= 1_500_000_000))
    plant.run(duration_s=1.0)
    assert plant.stats["rx_errors"] > 0 and plant.stats["tx_errors"] > 0
    assert plant.stats["inner_steps"] == round(1.0 * PlantRunConfig().plant_rate_hz)
    assert plant.avr["G1"].vs == 0.0  # nothing was ever commanded
    bus.shutdown()


def test_pss_hil_warns_about_plant_stalls_and_late_commands() -> None:
    from sim_hil.hil.hil_cli import plant_warnings

    assert (
        plant_warnings({"max_late_ms": 2.0, "command_timing": {"commands": 240, "late": 3}}) == []
    )
    (stall,) = plant_warnings({"max_late_ms": 95.2, "late_wakeups": 4})
    assert "95 ms" in stall and "4 late steps" in stall
    (late,) = plant_warnings({"command_timing": {"commands": 100, "late": 20}})
    assert "20 of 100" in late
    assert plant_warnings({}) == []
