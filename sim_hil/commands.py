"""The plant emulator's ``pss`` commands: ``study``, ``plant`` and ``hil``.

:func:`register` is the ``pss.commands`` entry point (``pyproject.toml``): ``pss`` calls it to
add these subparsers when the plant emulator is installed. Building the parsers imports only
the scenario table; each command imports what it runs (numpy models, rich, matplotlib) when
it runs.
"""

from __future__ import annotations

import argparse
from typing import Any

from firmware_py.errors import PssError

__all__ = ["register", "scenario_help"]


def scenario_help() -> str:
    """The named scenarios, one per line, for ``--help`` (argparse keeps the lines with
    :class:`argparse.RawDescriptionHelpFormatter`)."""
    from sim_hil.scenarios import FAMILIES, LIBRARY_LAYOUTS, NAMED, library_disturbances

    width = max(len(n) for n in NAMED)
    lines = [f"  {name:<{width}}  {sc.description}" for name, sc in NAMED.items()]
    layouts = ", ".join(LIBRARY_LAYOUTS)
    fam = ", ".join(FAMILIES)
    return (
        "named scenarios ('all' runs each):\n"
        + "\n".join(lines)
        + "\n\nfive-machine library (not in 'all'): mm-lib-<disturbance>-on-<layout>, layouts"
        f" {layouts};\n  disturbances: {', '.join(library_disturbances())}\n"
        f"  families (one word runs them): {fam}"
    )


def _triple(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers, got {text!r}")
    try:
        a, b, c = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not numbers: {text!r}") from None
    return a, b, c


def register(sub: Any) -> None:
    """Add ``study``, ``plant`` and ``hil`` to ``pss``'s subparsers."""
    _add_study_parsers(sub)
    from sim_hil.hil.plant_main import add_plant_parser, run_plant

    add_plant_parser(sub)
    sub.choices["plant"].set_defaults(run=run_plant)
    _add_hil_parser(sub)


def _add_study_parsers(sub: Any) -> None:
    raw = argparse.RawDescriptionHelpFormatter
    study = sub.add_parser("study", help="offline (lock-step, faster than real time) studies")
    study.set_defaults(run=_run_study)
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
    arma.add_argument(
        "--a", type=_triple, required=True, metavar="A1,A2,A3", help="A(z⁻¹) coefficients"
    )
    arma.add_argument(
        "--b", type=_triple, required=True, metavar="B1,B2,B3", help="B(z⁻¹) coefficients"
    )
    arma.add_argument("--noise", type=float, default=0.02, help="noise std (default 0.02)")
    arma.add_argument(
        "--reference",
        default="square:50",
        help="'zero' or 'square:HALF_PERIOD' (default square:50)",
    )
    arma.add_argument("--steps", type=int, default=1000, help="number of steps (default 1000)")
    arma.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    arma.add_argument("--json", metavar="PATH", help="write the metrics as JSON")
    arma.add_argument("--plot", metavar="DIR", help="write PNG figures into DIR")

    run = ssub.add_parser(
        "run",
        help="power-system scenarios: no PSS vs fixed stabilisers vs APSS",
        formatter_class=raw,
        description=(
            "Run each scenario (a name, 'all', a family such as mm-library, or a YAML file)\n"
            "with each stabiliser, lock-step and faster than real time, with the firmware\n"
            "Controller sampled at 20 Hz. Prints a table per run as it finishes, then the\n"
            "metrics, the tuned stabilisers' settings and the modes; --json writes\n"
            "{'runs': [{'scenario', 'pss', 'metrics', ...}]}; --plot one PNG per scenario;\n"
            "--export COMTRADE and CSV files per run. Metrics: docs/studies.md.\n\n"
            + scenario_help()
        ),
    )
    run.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="name, 'all' or YAML file")
    run.add_argument(
        "--pss",
        default="none,cpss,apss",
        help=(
            "comma-separated subset of none,cpss,pss1a-tuned,pss2b,apss (default"
            " none,cpss,apss); pss1a-tuned and pss2b are tuned at the scenario's operating"
            " point and their settings printed (docs/studies.md, 'Fixed stabilisers')"
        ),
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
        default=60.0,
        metavar="SECONDS",
        help="identifier commissioning before each APSS run (default 60 s; 0: none)",
    )
    run.add_argument(
        "--apss-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="change one setting of the studies' APSS configuration (dotted, as in the "
        "board's YAML: identifier.order=6, supervisor.enabled=false, "
        "pole_shift.alpha_min_ratio=0.85; the value is read as YAML); repeat for more; "
        "the JSON records them",
    )
    run.add_argument(
        "--seeds",
        type=int,
        default=1,
        metavar="N",
        help="APSS runs with commissioning seeds seed+0 … seed+N−1; prints median [min, max] "
        "of IAE vs none and vs CPSS and of the chatter ratio (default 1)",
    )
    run.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="spread the runs over an embedded Dask cluster of N worker processes "
        "(default: the idle cores, measured over 0.1 s, at most one per run; serial when "
        "that is fewer than two or when the study is too short for Dask's ~2 s start-up to "
        "pay; 0: one after the other in this process, no Dask)",
    )
    run.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on an existing Dask cluster instead, e.g. tcp://127.0.0.1:8786 (its "
        "workers need this project installed)",
    )
    run.add_argument("--json", metavar="PATH", help="write the runs as JSON")
    run.add_argument("--plot", metavar="DIR", help="write one PNG per scenario into DIR")
    run.add_argument(
        "--export",
        metavar="DIR",
        help="write each run as COMTRADE (IEEE C37.111-2013 .cfg + .dat) and CSV into DIR",
    )

    tune = ssub.add_parser(
        "tune",
        help="the oracle: the best fixed gain of a tuned PSS1A or PSS2B for each scenario",
        formatter_class=raw,
        description=(
            "Tune a PSS1A (speed input) or a PSS2B (dual input) at each scenario's operating\n"
            "point by phase compensation and gain margin (as 'pss study run --pss pss1a-tuned'\n"
            "does), then search the gain that minimises the scenario's speed IAE by running it:\n"
            "the tuned gain × 1/16 … 16 (steps of 2), then a golden-section search between the\n"
            "best point's neighbours. Prints each scenario's tuned settings, every gain tried\n"
            "and the best; a run that loses synchronism counts as infinite IAE.\n"
            "Method: docs/studies.md, 'Fixed stabilisers'.\n\n" + scenario_help()
        ),
    )
    tune.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="name, family or YAML file")
    tune.add_argument(
        "--pss", default="pss1a", choices=("pss1a", "pss2b"), help="stabiliser (default pss1a)"
    )
    tune.add_argument(
        "--refine",
        type=int,
        default=10,
        metavar="N",
        help="golden-section steps after the grid (default 10; 0: the grid only)",
    )
    tune.add_argument("--json", metavar="PATH", help="write the searches as JSON")

    modes = ssub.add_parser(
        "modes",
        help="operating point and electromechanical modes of a scenario's plant",
        formatter_class=raw,
        description="Linearise the plant at the scenario's operating point and list its\n"
        "electromechanical modes (frequency, damping ratio, participating machines).\n\n"
        + scenario_help(),
    )
    modes.add_argument("scenario", metavar="SCENARIO", help="name or YAML file")
    modes.add_argument(
        "--pss", default="none", choices=("none", "cpss"), help="stabiliser (default none)"
    )
    modes.add_argument("--json", metavar="PATH", help="write the report as JSON")
    from sim_hil.studies.envelope_cli import add_envelope_parser  # pss study envelope

    add_envelope_parser(ssub)


def _add_hil_parser(sub: Any) -> None:
    hil = sub.add_parser(
        "hil",
        help="run a scenario in real time: plant and controller(s) as processes over CAN",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Start the plant emulator and one controller process per stabilised unit, run\n"
            "the scenario in real time over the embedded loopback-TCP CAN transport (default)\n"
            "or SocketCAN, and report the same metrics as 'pss study run', next to the\n"
            "lock-step results of the same controller and of no PSS. Prints the hub's\n"
            "endpoint, so that cantools monitor or a python-can logger can attach.\n\n"
            + scenario_help()
        ),
    )
    hil.set_defaults(run=_run_hil)
    hil.add_argument(
        "--scenario", required=True, help="scenario name, 'all' (each in turn) or YAML file"
    )
    hil.add_argument(
        "--bus",
        default="embedded",
        help="embedded (default: loopback TCP hub in the plant) or socketcan:CHANNEL",
    )
    hil.add_argument(
        "--commission",
        type=float,
        default=60.0,
        metavar="SECONDS",
        help="identifier commissioning, as in pss study run (default 60 s)",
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
        "'controllers' (each one's exit report: counters, deadline statistics), "
        "'controller_exit_codes', 'plant' and 'workdir'; with several scenarios these are "
        "under 'scenarios' by name",
    )
    hil.add_argument("--plot", metavar="DIR", help="write a PNG: HIL vs lock-step")
    hil.add_argument(
        "--export",
        metavar="DIR",
        help="write the plant capture as COMTRADE (.cfg + .dat) and CSV into DIR",
    )
    hil.add_argument(
        "--can-log",
        metavar="FILE",
        help="log every CAN frame with python-can's logger for FILE's suffix "
        "(.blf, .asc, .log, .csv, .trc); decode it with protocol/pss.dbc",
    )
    hil.add_argument(
        "--workdir",
        metavar="DIR",
        help="keep configs, logs and the capture here (default: a temp dir)",
    )
    hil.add_argument(
        "--no-lockstep", action="store_true", help="skip the lock-step comparison runs"
    )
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


def _run_hil(args: argparse.Namespace) -> int:
    from sim_hil.hil.hil_cli import run_hil_command

    return run_hil_command(args)


def _run_scenarios(args: argparse.Namespace) -> int:
    from sim_hil.studies.study_cli import run_scenarios

    return run_scenarios(args)


def _scenario_modes(args: argparse.Namespace) -> int:
    from firmware_py.fileio import write_json
    from sim_hil.scenarios import resolve
    from sim_hil.studies.modes import modes_report, print_modes

    found = resolve(args.scenario)
    if len(found) != 1:
        raise PssError(f"pss study modes takes one scenario, not {args.scenario!r}")
    scenario = found[0]
    report = modes_report(scenario, args.pss)
    print_modes(report, scenario.name)
    if args.json:
        write_json(args.json, report)
    return 0


def _run_study(args: argparse.Namespace) -> int:
    if args.study == "run":
        return _run_scenarios(args)
    if args.study == "modes":
        return _scenario_modes(args)
    if args.study == "tune":
        from sim_hil.studies.study_cli import run_tune

        return run_tune(args)
    if args.study == "envelope":
        from sim_hil.studies.envelope_cli import run_envelope

        return run_envelope(args)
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
        return 1
    return 0
