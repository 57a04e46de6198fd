"""The APSS with its identifier forced to a wrong model: what the supervisor is for.

From ``from_s`` of the run on, every period, the identifier's state is overwritten through
its public ``restore`` with the model it held at that moment, made wrong one of these ways,
and a covariance 10⁻⁹ of its own so that the one update of the period cannot undo it. The
model stays wrong for the whole run: the worst case for a supervisor that must act whatever
the identifier believes (docs/apss.md, "Supervisor"; tests/sim_hil/test_supervisor_wrong_model.py).

``b``
    the sign of b (all three) flipped: the control acts the wrong way round;
``b1``
    the sign of b1 alone flipped;
``pole1``
    the real pole of a(z) moved to z = 1, the oscillatory pair kept.

The commissioning controllers are left alone (the runners build the run's controllers with
``make_controller``). Works on both builds (``restore`` is a method of the compiled class).

Usage::

    python -m sim_hil.studies.forced_model smib-weak-tie,mm-g3-step b,b1,pole1 --seeds 5
        [--input dp]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from firmware_py.config import ControllerConfig
from firmware_py.controller import Controller, Status, StepResult
from firmware_py.errors import ConfigError
from firmware_py.identifier import weights_from_arma
from sim_hil.scenarios import Scenario, resolve
from sim_hil.studies.dispatch import runner_for
from sim_hil.studies.results import RunResult, loss_of_synchronism

KINDS = ("b", "b1", "pole1")
Model = tuple[tuple[float, float, float], tuple[float, float, float]]


def wrong_model(kind: str, arma: Sequence[float]) -> Model:
    """The order-3 model ``arma`` (a1, a2, a3, b1, b2, b3) made wrong by ``kind``."""
    a, b = [float(v) for v in arma[:3]], [float(v) for v in arma[3:6]]
    if kind == "b1":
        b[0] = -b[0]
    elif kind == "b":
        b = [-x for x in b]
    elif kind == "pole1":
        r = np.roots([1.0, *a])
        r[int(np.argmin(np.abs(r.imag)))] = 1.0
        a = [float(v) for v in np.real(np.poly(r))[1:]]
    else:
        raise ConfigError("kind", f"must be one of {list(KINDS)}, got {kind!r}")
    return (a[0], a[1], a[2]), (b[0], b[1], b[2])


class ForcedController:
    """A firmware :class:`Controller` whose identifier is held at a wrong model from
    ``from_s`` into the run on (module docstring); everything else is delegated.

    ``handed_at``: the first period (from the run's start) the output carried
    ``Status.SUPERVISOR``, or None.
    """

    def __init__(self, config: ControllerConfig, kind: str, from_s: float = 1.0) -> None:
        if kind not in KINDS:
            raise ConfigError("kind", f"must be one of {list(KINDS)}, got {kind!r}")
        if config.identifier.order != 3:
            raise ConfigError("identifier.order", "the forcing is written for order 3")
        self.controller = Controller(config)
        self.kind = kind
        self._from = round(from_s / config.period_s)
        self._n = 0
        self._model: Model | None = None
        self.handed_at: int | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.controller, name)

    def step(self, y: float, valid: bool = True) -> StepResult:
        c = self.controller
        if self._n >= self._from:
            ident = c.identifier
            if self._model is None:
                self._model = wrong_model(self.kind, ident.arma())
            snap = ident.snapshot()
            snap["theta"] = [float(v) for v in weights_from_arma(*self._model)]
            snap["P"] = (np.asarray(snap["P"]) * 1e-9).tolist()
            ident.restore(snap)
        r = c.step(y, valid)
        if self.handed_at is None and int(r.flags) & int(Status.SUPERVISOR):
            self.handed_at = self._n
        self._n += 1
        return r


def forced_run(
    scenario: Scenario,
    kind: str,
    input_signal: str = "speed",
    from_s: float = 1.0,
    config: ControllerConfig | None = None,
) -> tuple[RunResult, list[ForcedController]]:
    """Run ``scenario`` with the APSS forced to the wrong model ``kind``; the result and the
    run's controllers (in ``pss_units`` order)."""
    made: list[ForcedController] = []

    def make(cfg: ControllerConfig) -> Controller:
        made.append(ForcedController(cfg, kind, from_s))
        return made[-1]  # type: ignore[return-value]  # duck-typed: step and attributes

    res = runner_for(scenario)(
        scenario, "apss", config=config, input_signal=input_signal, make_controller=make
    )
    return res, made


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m sim_hil.studies.forced_model",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("scenarios", help="comma-separated scenario names")
    ap.add_argument("kinds", help=f"comma-separated subset of {','.join(KINDS)}")
    ap.add_argument("--seeds", type=int, default=5, help="APSS commissioning seeds 0..N-1")
    ap.add_argument("--input", choices=("speed", "dp"), default="speed")
    ap.add_argument("--from-s", type=float, default=1.0, help="forcing starts here, s")
    args = ap.parse_args(argv)
    try:
        scenarios = [s for name in args.scenarios.split(",") for s in resolve(name.strip())]
        kinds = [k.strip() for k in args.kinds.split(",")]
        for k in kinds:
            wrong_model(k, (0.0,) * 6)
        if args.seeds < 1:
            raise ConfigError("--seeds", f"must be >= 1, got {args.seeds}")
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(
        "case | forced | speed IAE / no PSS, median [min, max] | seeds that lost sync | "
        "hand-over period per seed (first unit)"
    )
    for sc in scenarios:
        none = runner_for(sc)(sc, "none", input_signal=args.input).metrics["iae_domega"]
        for k in kinds:
            ratios, lost, handed = [], 0, []
            for seed in range(args.seeds):
                res, ctls = forced_run(
                    dataclasses.replace(sc, seed=seed), k, args.input, args.from_s
                )
                ratios.append(res.metrics["iae_domega"] / none)
                lost += bool(loss_of_synchronism(res))
                handed.append(ctls[0].handed_at if ctls else None)
            med = statistics.median(ratios)
            print(
                f"{sc.name} | {k} | {med:.2f} [{min(ratios):.2f}, {max(ratios):.2f}] | "
                f"{lost}/{args.seeds} | {handed}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
