"""The ``pss`` command: one console script with subcommands.

Library code raises :class:`~firmware_py.errors.PssError`; only :func:`main` turns errors into
messages and exit codes (0 ok, 1 a check failed, 2 bad input or configuration).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from firmware_py.errors import PssError

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2


def _triple(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers, got {text!r}")
    try:
        a, b, c = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not numbers: {text!r}") from None
    return a, b, c


def _add_study_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    study = sub.add_parser("study", help="offline (lock-step, faster than real time) studies")
    ssub = study.add_subparsers(dest="study", required=True, metavar="STUDY")

    lin = ssub.add_parser(
        "linear-example",
        help="the linear example of eq. 3.46 (Figs 3.2-3.3)",
        description=(
            "Run the pole-shift controller with on-line FLN identification on the unstable "
            "third-order plant of eq. 3.46 with 2 %% white noise and a ±1 square-wave "
            "reference (50-sample half period), 1000 steps. Prints the metrics; exit 1 if "
            "the closed loop is unstable or the RMS tracking error after step 100 exceeds "
            "0.15."
        ),
    )
    lin.add_argument("--json", metavar="PATH", help="write the metrics as JSON")
    lin.add_argument("--plot", metavar="DIR", help="write PNG figures into DIR")
    lin.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    lin.add_argument("--steps", type=int, default=1000, help="number of steps (default 1000)")

    arma = ssub.add_parser(
        "arma",
        help="the controller on any third-order ARMA plant",
        description=(
            "Plant y(t) = −a1 y(t−1) − a2 y(t−2) − a3 y(t−3) + b1 u(t−1) + b2 u(t−2) + "
            "b3 u(t−3) + e(t), controlled by FLN + pole shift."
        ),
    )
    arma.add_argument("--a", type=_triple, required=True, metavar="A1,A2,A3")
    arma.add_argument("--b", type=_triple, required=True, metavar="B1,B2,B3")
    arma.add_argument("--noise", type=float, default=0.02, help="noise std (default 0.02)")
    arma.add_argument(
        "--reference",
        default="square:50",
        help="'zero' or 'square:HALF_PERIOD' (default square:50)",
    )
    arma.add_argument("--steps", type=int, default=1000)
    arma.add_argument("--seed", type=int, default=0)
    arma.add_argument("--json", metavar="PATH")
    arma.add_argument("--plot", metavar="DIR")

    run = ssub.add_parser(
        "run",
        help="power-system scenarios: no PSS vs CPSS vs APSS",
        description=(
            "Run each scenario (a name, 'all', or a YAML file) with each stabiliser, lock-step "
            "and faster than real time, with the firmware Controller sampled at 20 Hz. Prints a "
            "table; --json writes {'runs': [{'scenario', 'pss', 'metrics': {...}}]}; --plot "
            "writes one PNG per scenario. Metrics are defined in the README."
        ),
    )
    run.add_argument("scenarios", nargs="+", metavar="SCENARIO")
    run.add_argument(
        "--pss",
        default="none,cpss,apss",
        help="comma-separated subset of none,cpss,apss (default all three)",
    )
    run.add_argument(
        "--input",
        default="speed",
        choices=("speed", "dp"),
        help="APSS input signal: speed (w0*domega, default) or dp (the thesis's dP)",
    )
    run.add_argument(
        "--commission",
        type=float,
        default=30.0,
        metavar="SECONDS",
        help="identifier commissioning before each APSS run (default 30 s; 0: none)",
    )
    run.add_argument("--json", metavar="PATH")
    run.add_argument("--plot", metavar="DIR")

    modes = ssub.add_parser(
        "modes",
        help="operating point and electromechanical modes of a scenario's plant",
        description="Linearise the plant at the scenario's operating point and list its "
        "electromechanical modes (frequency, damping ratio, participating machines).",
    )
    modes.add_argument("scenario", metavar="SCENARIO")
    modes.add_argument("--pss", default="none", choices=("none", "cpss"))
    modes.add_argument("--json", metavar="PATH")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``pss``."""
    parser = argparse.ArgumentParser(
        prog="pss",
        description="FLN adaptive power system stabilizer: studies, plant emulator, controller.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_study_parsers(sub)
    from firmware_py.service.runner import add_controller_parser

    add_controller_parser(sub)
    from firmware_py.operator_tools import add_operator_parsers
    from sim_hil.hil.plant_main import add_plant_parser

    add_operator_parsers(sub)
    add_plant_parser(sub)
    hil = sub.add_parser(
        "hil",
        help="run a scenario in real time: plant and controller(s) as processes over CAN",
        description=(
            "Start the plant emulator and one controller process per stabilised unit, run "
            "the scenario in real time over the embedded loopback-TCP CAN transport (default) "
            "or SocketCAN, and report the same metrics as 'pss study run', next to the "
            "lock-step result of the same controller."
        ),
    )
    hil.add_argument("--scenario", required=True, help="scenario name or YAML file")
    hil.add_argument(
        "--bus",
        default="embedded",
        help="embedded (default: loopback TCP hub in the plant) or socketcan:CHANNEL",
    )
    hil.add_argument(
        "--commission",
        type=float,
        default=30.0,
        metavar="SECONDS",
        help="identifier commissioning, as in pss study run (default 30 s)",
    )
    hil.add_argument(
        "--pss",
        default="apss",
        metavar="MODE|UNIT=MODE,...",
        help="controllers' output mode: apss (default), cpss (the digital PSS1A) or off, for "
        "every unit or per unit (G1=cpss,G2=apss); with any non-APSS unit, and on the light "
        "plant (arma-* scenarios), the lock-step twin of those controllers and a no-PSS run "
        "are compared per unit",
    )
    hil.add_argument(
        "--json",
        metavar="PATH",
        help="write {'runs': [...]} like pss study run, with 'units' (per-unit comparison), "
        "'controllers' (each one's exit report: counters, deadline statistics) and 'plant'",
    )
    hil.add_argument("--plot", metavar="DIR", help="write a PNG: HIL vs lock-step")
    hil.add_argument(
        "--workdir",
        metavar="DIR",
        help="keep configs, logs and the capture here (default: a temp dir)",
    )
    hil.add_argument("--no-lockstep", action="store_true", help="skip the lock-step comparison run")
    hil.add_argument(
        "--telemetry",
        type=int,
        metavar="PORT",
        help="controllers publish zenoh telemetry on tcp/127.0.0.1:PORT(+i), "
        "for pss monitor / pss record",
    )
    hil.add_argument(
        "--realtime",
        action="store_true",
        help="controllers run with SCHED_FIFO 80 pinned to the last CPU, mlockall, gc.freeze "
        "and that CPU kept out of deep idle states (needs root; each refused step is a "
        "warning in the controller log)",
    )
    return parser


def _run_scenarios(args: argparse.Namespace) -> int:
    from firmware_py.fileio import write_json
    from sim_hil.scenarios import resolve
    from sim_hil.studies.run_report import (
        plot_scenario,
        print_mode_table,
        print_run_table,
        study_json,
    )
    from sim_hil.studies.runner import PSS_KINDS, runner_for

    kinds = [k.strip() for k in args.pss.split(",") if k.strip()]
    bad = [k for k in kinds if k not in PSS_KINDS]
    if bad or not kinds:
        raise PssError(
            f"--pss: unknown stabiliser(s) {bad or kinds}; choose from {list(PSS_KINDS)}"
        )
    if args.commission < 0:
        raise PssError("--commission must be ≥ 0")
    scenarios = [s for name in args.scenarios for s in resolve(name)]
    results = []
    from rich.progress import Progress

    with Progress(transient=True) as progress:
        task = progress.add_task("simulating", total=len(scenarios) * len(kinds))
        for sc in scenarios:
            run = runner_for(sc)
            per = []
            for k in kinds:
                progress.update(task, description=f"{sc.name} / {k}")
                per.append(run(sc, k, input_signal=args.input, commission_s=args.commission))
                progress.advance(task)
            results.extend(per)
            if args.plot:
                plot_scenario(per, args.plot)
    print_run_table(results)
    print_mode_table(results)
    if args.json:
        write_json(args.json, study_json(results))
    if args.plot:
        print(f"wrote {len(scenarios)} figure(s) to {args.plot}")
    return EXIT_OK


def _scenario_modes(args: argparse.Namespace) -> int:
    from firmware_py.fileio import write_json
    from sim_hil.scenarios import resolve
    from sim_hil.studies.modes import modes_report, print_modes

    (scenario,) = resolve(args.scenario)[:1]
    report = modes_report(scenario, args.pss)
    print_modes(report, scenario.name)
    if args.json:
        write_json(args.json, report)
    return EXIT_OK


def _run_study(args: argparse.Namespace) -> int:
    if args.study == "run":
        return _run_scenarios(args)
    if args.study == "modes":
        return _scenario_modes(args)
    from sim_hil.models.arma import LINEAR_EXAMPLE_A, LINEAR_EXAMPLE_B
    from sim_hil.studies.arma import Reference, run_arma_study, write_json
    from sim_hil.studies.report import print_arma_metrics

    if args.study == "linear-example":
        a, b, noise, ref, stem = (
            LINEAR_EXAMPLE_A,
            LINEAR_EXAMPLE_B,
            0.02,
            Reference(),
            "linear-example",
        )
    else:
        if args.noise < 0:
            raise PssError("--noise must be ≥ 0")
        a, b, noise, ref, stem = args.a, args.b, args.noise, Reference.parse(args.reference), "arma"
    result = run_arma_study(a, b, noise, ref, args.steps, args.seed)
    print_arma_metrics(result, title=f"pss study {args.study} (seed {args.seed})")
    if args.json:
        write_json(result, args.json)
    if args.plot:
        from sim_hil.studies.arma_plots import plot_arma_study

        for p in plot_arma_study(result, args.plot, stem):
            print(f"wrote {p}")
    m = result.metrics
    if args.study == "linear-example" and not (
        m["closed_loop_stable"] and m["rms_tracking_error"] <= 0.15
    ):
        return EXIT_CHECK_FAILED
    return EXIT_OK


_VALUE_OPTIONS = ("--a", "--b")
"""Options whose value often starts with '-' (a1 < 0); argparse would read it as an option."""


def _join_negative_values(argv: Sequence[str]) -> list[str]:
    out: list[str] = []
    it = iter(argv)
    for tok in it:
        if tok in _VALUE_OPTIONS:
            nxt = next(it, None)
            out.append(tok if nxt is None else f"{tok}={nxt}")
        else:
            out.append(tok)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pss`` console script."""
    parser = build_parser()
    args = parser.parse_args(_join_negative_values(sys.argv[1:] if argv is None else argv))
    try:
        if args.command == "study":
            return _run_study(args)
        if args.command == "controller":
            from firmware_py.service.runner import run_controller

            return run_controller(args)
        if args.command in ("record", "monitor", "plot", "command"):
            from firmware_py import operator_tools as ot

            runs = {"record": ot.run_record, "monitor": ot.run_monitor, "plot": ot.run_plot}
            runs["command"] = ot.run_command
            return runs[args.command](args)
        if args.command == "plant":
            from sim_hil.hil.plant_main import run_plant

            return run_plant(args)
        if args.command == "hil":
            from sim_hil.hil.hil_cli import run_hil_command

            return run_hil_command(args)
    except PssError as exc:
        print(f"pss: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"pss: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("pss: interrupted", file=sys.stderr)
        return 130
    parser.error(f"unknown command {args.command!r}")  # pragma: no cover
    return EXIT_BAD_INPUT  # pragma: no cover


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
