"""Print what the vcan HIL tests measured: ``python -m tests.vcan.summary DIR``.

DIR is the artifacts directory of the vcan stage (``scripts/vcan-vm.sh --artifacts DIR``,
``out/vcan`` in ``.ci/run``), where the HIL tests wrote ``hil-closed-loop.json``,
``hil-faults.json`` and ``hil-faults-periods.json``. Missing files are said, not an error.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any


def _load(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _deadline(rep: dict[str, Any]) -> str:
    """A controller's deadline statistics and sample ages, in ms."""
    d, age = rep["deadline"], rep.get("sample_age", {})
    lat, exe = d["latency_us"], d["exec_us"]
    return (
        f"{d['cycles']} cycles at {d['period_us'] / 1e3:g} ms, {d['overruns']} overruns, "
        f"{d['missed']} missed; wake-up p50 {lat['p50'] / 1e3:.2f} / p99 {lat['p99'] / 1e3:.2f}"
        f" ms, exec p50 {exe['p50'] / 1e3:.2f} / p99 {exe['p99'] / 1e3:.2f} ms (max "
        f"{exe['max'] / 1e3:.2f}); sample age p50 {age.get('p50_us', float('nan')) / 1e3:.1f} "
        f"ms ({age.get('kernel_stamped')} of {age.get('count')} from kernel stamps)"
    )


def lines(out: Path) -> list[str]:
    """The summary's lines for the artifacts in ``out``."""
    text: list[str] = []
    cl = _load(out / "hil-closed-loop.json")
    if cl is None:
        text.append(f"no {out / 'hil-closed-loop.json'}")
    else:
        for name, u in sorted(cl.get("units", {}).items()):
            text.append(
                f"HIL {name} ({u['mode']}): IAE vs no PSS {u['iae_ratio_vs_none']:.3f} "
                f"(lock-step {u['iae_ratio_lockstep_vs_none']:.3f}); HIL vs lock-step IAE "
                f"{100 * u['iae_hil_vs_lockstep']:+.2f} %, max |ΔΔω| "
                f"{u['domega_max_dev_pu']:.2e} of {u['domega_peak_pu']:.2e} pu"
            )
        for name, rep in sorted(cl.get("controllers", {}).items()):
            text.append(f"controller {name}: {_deadline(rep)}")
        ct = cl.get("plant", {}).get("command_timing", {})
        if ct:
            text.append(f"plant: {ct.get('commands')} commands, {ct.get('late')} late")
    faults = _load(out / "hil-faults.json")
    if faults is not None and "report" in faults:
        text.append(f"controller G1 (faults run): {_deadline(faults['report'])}")
    periods = _load(out / "hil-faults-periods.json")
    if periods is None:
        text.append(f"no {out / 'hil-faults-periods.json'}")
    else:
        for key, value in periods.items():
            text.append(f"fault {key}: {json.dumps(value)}")
    return text


def main(argv: list[str] | None = None) -> int:
    """Print the summary of ``argv[0]`` (default ``out/vcan``); always exit 0."""
    args = sys.argv[1:] if argv is None else argv
    for line in lines(Path(args[0] if args else "out/vcan")):
        print(line)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
