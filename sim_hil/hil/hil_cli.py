"""The ``pss hil`` command: progress display, table, JSON and figure."""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path
from typing import Any

from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from firmware_py.fileio import write_json
from sim_hil.hil.lograte import configure_process_logging
from sim_hil.hil.orchestrate import hil_realtime, hil_units, parse_modes, run_hil
from sim_hil.scenarios import resolve
from sim_hil.studies.report import make_console
from sim_hil.studies.run_report import plot_scenario, print_run_table

PLANT_STALL_WARN_MS = 10.0
"""A plant step later than this (ms) makes the run suspect: ten 200 Hz samples at least."""


def plant_warnings(stats: dict[str, Any]) -> list[str]:
    """What in the plant's stats makes a HIL run differ from its lock-step twin."""
    out = []
    late_ms = float(stats.get("max_late_ms", 0.0) or 0.0)
    if late_ms > PLANT_STALL_WARN_MS:
        out.append(
            f"the plant fell behind real time by up to {late_ms:.0f} ms "
            f"({stats.get('late_wakeups', 0)} late steps): samples and commands were late for "
            "that long, so this run may differ from the lock-step result; run it again"
        )
    ct = stats.get("command_timing", {})
    n, late = int(ct.get("commands", 0) or 0), int(ct.get("late", 0) or 0)
    if n and late > 0.05 * n:
        out.append(
            f"{late} of {n} commands arrived more than one plant step after their sample "
            "(see command_timing): the controllers are slower than the phase lead allows"
        )
    return out


def print_unit_comparison(units: dict[str, dict[str, Any]], console: Any) -> None:
    """One line per unit: IAE of HIL, lock-step twin and no PSS, and how close HIL and twin
    are (see :mod:`sim_hil.hil.twin`)."""
    for name, u in sorted(units.items()):
        text = f"{name} ({u['mode']}): IAE HIL {u['hil']['iae_domega']:.4e} pu·s"
        if "lockstep" in u:
            text += (
                f", lock-step {u['lockstep']['iae_domega']:.4e} "
                f"({100 * u['iae_hil_vs_lockstep']:+.2f} %)"
                f"; max |Δω HIL − lock-step| {u['domega_max_dev_pu']:.2e} pu of a "
                f"{u['domega_peak_pu']:.2e} pu peak"
            )
        if "iae_ratio_vs_none" in u:
            text += (
                f"; against no PSS: HIL {u['iae_ratio_vs_none']:.3f}, lock-step "
                f"{u['iae_ratio_lockstep_vs_none']:.3f}"
            )
        console.print(text)


def hub_endpoint_text(bus: dict[str, Any]) -> str:
    """Where the run's CAN traffic can be watched, with the command line to do it."""
    dbc = Path(__file__).resolve().parents[2] / "protocol" / "pss.dbc"
    if bus.get("interface") == "socketcand":
        o = bus.get("options", {})
        host, port, ch = o.get("host"), o.get("port"), bus.get("channel")
        return (
            f"CAN bus: socketcand hub on {host}:{port}, channel {ch}; watch it with\n"
            f"  cantools monitor -i socketcand -c {ch} --bus-kwargs host={host} port={port} {dbc}"
        )
    return (
        f"CAN bus: {bus.get('interface')} {bus.get('channel')}; cantools monitor -i "
        f"{bus.get('interface')} -c {bus.get('channel')} {dbc}"
    )


def run_hil_command(args: argparse.Namespace) -> int:
    """Entry of ``pss hil``: each scenario ('all' runs every named one) in turn."""
    if not logging.getLogger().handlers:
        configure_process_logging(logging.WARNING)
    scenarios = resolve(args.scenario)
    can_log = getattr(args, "can_log", None)
    if can_log:
        from sim_hil.canlog import check_log_path

        check_log_path(can_log)
    console = make_console()
    rows: list[Any] = []
    details: dict[str, dict[str, Any]] = {}
    worst = 0
    for scenario in scenarios:
        log_path = None
        if can_log:
            p = Path(can_log)
            log_path = (
                p if len(scenarios) == 1 else p.with_name(f"{p.stem}-{scenario.name}{p.suffix}")
            )
        per, code, details[scenario.name] = _run_one(args, scenario, console, log_path)
        rows += per
        worst = max(worst, code)
    if args.json:
        doc: dict[str, Any] = {
            "runs": [{"scenario": r.scenario, "pss": r.pss, "metrics": r.metrics} for r in rows]
        }
        if len(details) == 1:  # one scenario: its details at the top level
            doc.update(next(iter(details.values())))
        else:
            doc["scenarios"] = details
        write_json(args.json, doc)
    if args.plot:
        for name in dict.fromkeys(r.scenario for r in rows):
            print(f"wrote {plot_scenario([r for r in rows if r.scenario == name], args.plot)}")
    return worst


def _run_one(
    args: argparse.Namespace, scenario: Any, console: Any, can_log: Path | None
) -> tuple[list[Any], int, dict[str, Any]]:
    """One scenario in real time; returns its table rows, its exit code and the details of
    ``--json`` (per-unit comparison, controller reports, plant statistics)."""
    modes = parse_modes(getattr(args, "pss", "apss"), hil_units(scenario))
    recorder: list[Any] = []

    def on_bus(bus: dict[str, Any]) -> None:
        console.print(hub_endpoint_text(bus))
        if can_log is not None:
            from sim_hil.canlog import CanLogRecorder

            recorder.append(CanLogRecorder(bus, can_log))

    started = time.monotonic()
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:.1f}/{task.total:.0f} s"),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    ) as prog:
        task = prog.add_task(f"HIL {scenario.name}", total=scenario.duration_s)

        def progress(t: float, total: float) -> None:
            prog.update(task, completed=t)

        if args.telemetry is not None:
            n = len(scenario.pss_units) if scenario.system != "smib" else 1
            eps = " ".join(f"--connect tcp/127.0.0.1:{args.telemetry + i}" for i in range(n))
            console.print(f"watch live: pss monitor {eps}")
        try:
            run = run_hil(
                scenario,
                bus=args.bus,
                commission_s=args.commission,
                workdir=_workdir(args, scenario.name),
                progress=progress,
                lockstep=not args.no_lockstep,
                scenario_arg=scenario.name if args.scenario == "all" else args.scenario,
                telemetry_port=args.telemetry,
                realtime=hil_realtime() if getattr(args, "realtime", False) else None,
                on_bus=on_bus,
                modes=modes,
            )
        finally:
            for r in recorder:
                r.stop()
    run.result.wall_s = time.monotonic() - started
    if can_log is not None:
        console.print(f"wrote the CAN log {can_log} (decode it with protocol/pss.dbc)")
    rows = [run.result]
    if run.units:
        print_unit_comparison(run.units, console)
    elif run.lockstep is not None:
        run.lockstep.pss = "apss (lock-step)"
        rows.append(run.lockstep)
        rows.insert(0, _no_pss(scenario))  # the "vs none" column of the table
    run.result.pss = f"{run.result.pss} (HIL)"
    if not run.units:
        print_run_table(rows, console)
    if run.lockstep is not None:
        a, b = run.result.metrics["iae_domega"], run.lockstep.metrics["iae_domega"]
        console.print(f"IAE HIL / lock-step = {a / b:.3f} ({100 * (a / b - 1):+.1f} %)")
    st = run.plant_stats
    console.print(
        f"plant: {st.get('frames_sent', 0)} frames sent, late wake-ups "
        f"{st.get('late_wakeups', 0)} (max {st.get('max_late_ms', 0)} ms); "
        f"AVR side: {st.get('avr', {})}; controllers exited "
        f"{run.controller_exit_codes}; files in {run.workdir}"
    )
    if "plant_log_error" in run.extra:
        console.print(
            f"[yellow]warning:[/] the plant's log was not written: {run.extra['plant_log_error']}"
        )
    for text in plant_warnings(st):
        console.print(f"[yellow]warning:[/] {text}")
    ct = st.get("command_timing", {})
    if ct.get("commands"):
        ph = ct["phase_ms"]
        console.print(
            f"commands: {ct['commands']} arrived {ph['p50']:.2f} ms (p50), {ph['p99']:.2f} ms "
            f"(p99) after their sample; {ct['late']} later than one plant step (act later "
            "than in the lock-step run)"
        )
    for name, rep in sorted(run.controller_reports.items()):
        d = rep.get("deadline", {})
        lat, io = d.get("latency_us", {}), d.get("io_us", {})
        if lat:
            console.print(
                f"controller {name}: {d.get('cycles', 0)} cycles, {d.get('missed', 0)} missed; "
                f"wake-up p99 {lat.get('p99', float('nan')):.0f} µs; frame read → command "
                f"sent p50 {io.get('p50', float('nan')):.0f} µs, p99 "
                f"{io.get('p99', float('nan')):.0f} µs"
            )
    if getattr(args, "export", None):
        from firmware_py.export.cli import write_recording
        from sim_hil.export import capture_recording

        rec = capture_recording(run.workdir / "plant.npz", scenario.first_event_s)
        for path in write_recording(rec, args.export, f"{scenario.name}-hil"):
            console.print(f"wrote {path}")
    bad = {n: c for n, c in run.controller_exit_codes.items() if c != 0}
    detail = {
        "units": run.units,
        "controllers": run.controller_reports,
        "controller_exit_codes": run.controller_exit_codes,
        "plant": run.plant_stats,
        "workdir": str(run.workdir),
    }
    return rows, 1 if bad else 0, detail


def _workdir(args: argparse.Namespace, name: str) -> Path | None:
    """--workdir itself for one scenario; a subdirectory per scenario for 'all'."""
    if not args.workdir:
        return None
    return Path(args.workdir) / name if args.scenario == "all" else Path(args.workdir)


def _no_pss(scenario: Any) -> Any:
    """The lock-step run without stabiliser (a few seconds), the reference of "vs none"."""
    from sim_hil.studies.dispatch import runner_for

    return runner_for(scenario)(scenario, "none")
