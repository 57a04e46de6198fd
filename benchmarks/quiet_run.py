"""24 h of quiet 20 Hz operation, then a step disturbance (sim_hil/studies/quiet.py).

Usage: python benchmarks/quiet_run.py [--hours H] [--json PATH]

Checks: every number finite, trace(P) bounded (reported against the bound), and the model
re-converged (one-step prediction of the new plant within 10 % of y's RMS over 0.5 s
windows, from then on) within 2 s of the disturbance. Exit 1 if a check fails.
"""

from __future__ import annotations

import argparse
import time

from firmware_py.fileio import write_json
from sim_hil.studies.quiet import run_quiet_then_disturb


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args()
    t0 = time.perf_counter()
    r = run_quiet_then_disturb(args.hours, progress_every=3600 * 20)
    wall = time.perf_counter() - t0
    print(f"{r.steps} steps ({args.hours} h quiet) in {wall:.1f} s wall")
    print(
        f"all finite: {r.all_finite}; max trace(P) {r.max_trace_p:.3g}; "
        f"max eig(P) at end of quiet {r.max_eig_p_end_quiet:.3g} (p_max {r.p_bound:.3g})"
    )
    print(f"re-converged {r.reconverge_s:.2f} s after the disturbance; |u| max {r.u_max_abs:.3f}")
    print(f"final model a1..b3: {', '.join(f'{v:+.4f}' for v in r.final_arma)}")
    if args.json:
        write_json(args.json, {**r.as_dict(), "wall_s": wall})
    ok = r.all_finite and r.max_eig_p_end_quiet <= 1.2 * r.p_bound and r.reconverge_s <= 2.0
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
