"""Operating cases of the five-machine system beyond Appendix C.6: load scaling and N-1.

Case 1 of C.6 holds the generator terminal voltages *and angles* as tabulated and takes
the generation from the network solution (:mod:`sim_hil.models.network.five_machine`). A
scaled case cannot hold the angles (the loads change), so it is a power flow:

* **load scale s**: every load admittance times s (at the case-1 voltages the load power
  scales by s); generators G2-G5 are PV buses scheduled at s times their case-1 active
  power (solved: 8.5787, 0.8095, 8.5669, 0.8507 pu) at their C.6 voltage magnitudes; G1 is
  the slack (angle 0, its C.6 voltage) and takes the rest, including the change of losses.
* **line out**: one line out of service before the run (N-1). The C.5 network is radial
  except for the double 3-6 circuit, so that is the only line whose loss leaves every
  machine connected; its parallel circuit becomes the one the fault events switch.

With s = 1 and no line out, :func:`five_machine_params` returns the C.6 data itself
(:data:`~sim_hil.models.multimachine_params.THESIS_MULTIMACHINE`), so case 1 is exactly
what it was. The machines are initialised from the solved power flow as for case 1; a
case whose excitation falls outside the exciter's limits raises ConfigError at the plant.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np

from firmware_py.errors import ConfigError
from sim_hil.models.multimachine_params import THESIS_MULTIMACHINE, MultiMachineParams
from sim_hil.models.network.five_machine import (
    THESIS_NETWORK,
    THESIS_SCHEDULE,
    GeneratorSchedule,
    scaled_loads,
    solve_generator_angles,
    solve_with_generator_voltages,
    without_line,
)


@functools.cache
def case1_generation() -> tuple[float, ...]:
    """Active power of G1..G5 in the case-1 network solution, pu (G3: 0.8095, not 1.8055)."""
    sol = solve_with_generator_voltages(THESIS_NETWORK, THESIS_SCHEDULE.phasors)
    return tuple(float(p) for p in sol.S_gen.real)


@functools.cache
def five_machine_params(load_scale: float = 1.0, line_out: str | None = None) -> MultiMachineParams:
    """The plant data (no CPSS) of case 1 with loads times ``load_scale`` and ``line_out`` out.

    Raises
    ------
    ConfigError
        ``network.load_scale`` / ``network.line_out`` for bad values (a line whose loss
        islands a bus), ``operating_point.load_scale`` when the power flow has no solution.
    """
    if not (math.isfinite(load_scale) and load_scale > 0.0):
        raise ConfigError("network.load_scale", f"must be finite and > 0, got {load_scale}")
    if load_scale == 1.0 and line_out is None:
        return THESIS_MULTIMACHINE
    net = THESIS_MULTIMACHINE.network
    if line_out is not None:
        net = without_line(net, line_out)
    net = scaled_loads(net, load_scale)
    target = tuple(load_scale * p for p in case1_generation())
    sched = THESIS_MULTIMACHINE.schedule
    sol = solve_generator_angles(net, sched.V, target)
    ng = net.n_generators
    schedule = GeneratorSchedule(
        P=tuple(float(v) for v in sol.S_gen.real),
        Q=tuple(float(v) for v in sol.S_gen.imag),
        V=sched.V,
        delta=tuple(float(v) for v in np.angle(sol.V[:ng])),
    )
    return replace(THESIS_MULTIMACHINE, network=net, schedule=schedule)


__all__ = ["case1_generation", "five_machine_params"]
