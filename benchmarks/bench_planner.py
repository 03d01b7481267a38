"""Benchmark of the planner (issue 5, section 6), all in one run on this machine.

Writes ``benchmarks/results/bench_planner.json`` (or ``--out``) with:

* wall time and SLSQP iterations of a minimum-torque solve of each phase of the
  default cycle at the script's durations;
* the minimum-time cycle by the line search and by the direct formulation
  (per phase tf, wall time, success);
* the same minimum-torque dig solved with SLSQP using finite-difference
  gradients (SciPy's 2-point differences of the objective and the constraints)
  instead of the analytic ones: wall time and final objective. Like for like,
  both are bare SLSQP runs from the same start on the same grid (the analytic
  one is also reported as the full solve, with its dense re-check and any grid
  refinement). At 8, the default 10 and 12 control points per actuator.

Run: ``python benchmarks/bench_planner.py``
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

import excavator_pin as ep

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_result

from excavator_pin.cycle import load_script, phase_client
from excavator_pin.planner import _initial_x, _Problem, _slsqp_min_torque
from excavator_pin.spline import BoundaryConditions


def clients(model, script):
    """Each phase's client with a full bucket for lift and dump (the default script's poses)."""
    payload = model.bucket.capacity * script.soil.gamma
    out = []
    for spec in script.phases:
        c = phase_client(model, spec.name, script, spec.start, spec.end, payload=payload)
        guess = np.vstack([spec.start, spec.via, spec.end]) if len(spec.via) else None
        out.append((spec, c, BoundaryConditions(spec.start, spec.end), guess))
    return out


def fd_dig(spec, client, bc, guess, opts):
    prob = _Problem(client, bc, opts, opts.samples)
    x0 = _initial_x(prob, spec.tf, guess)
    tf = spec.tf
    t0 = time.perf_counter()
    res = minimize(
        lambda x: prob.evaluate(x, tf, False)["J"],
        x0,
        method="SLSQP",
        bounds=prob.bounds(),
        constraints=[{"type": "ineq", "fun": lambda x: 1.0 - opts.margin - prob.evaluate(x, tf, False)["ratio"]}],
        options={"maxiter": opts.maxiter, "ftol": opts.ftol},
    )
    return time.perf_counter() - t0, res


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_planner.json"))
    args = p.parse_args()
    model = ep.load_model()
    script = load_script(model)
    opts = script.options
    cl = clients(model, script)
    result = {"benchmark": "bench_planner", "options": opts.__dict__, "min_torque": {}, "min_time": {}}
    for spec, c, bc, guess in cl:
        r = ep.solve_min_torque(c, bc, spec.tf, options=opts, guess=guess, phase=spec.name)
        result["min_torque"][spec.name] = {
            "tf_s": spec.tf,
            "wall_s": r.solve_time,
            "iterations": r.iterations,
            "objective": r.objective,
            "success": r.success,
        }
    for method, fn in (("line_search", ep.solve_min_time), ("direct", ep.solve_min_time_direct)):
        per = {}
        t0 = time.perf_counter()
        for spec, c, bc, guess in cl:
            r = fn(c, bc, spec.tf, options=opts, guess=guess, phase=spec.name)
            per[spec.name] = {
                "tf_s": r.tf,
                "wall_s": r.solve_time,
                "iterations": r.iterations,
                "success": r.success,
                "active": r.active_constraints,
                "message": r.message,
            }
        result["min_time"][method] = {
            "cycle_s": sum(v["tf_s"] for v in per.values()),
            "wall_s": time.perf_counter() - t0,
            "all_success": all(v["success"] for v in per.values()),
            "phases": per,
        }
    ls, di = result["min_time"]["line_search"], result["min_time"]["direct"]
    result["min_time"]["direct_vs_line_search"] = {
        "tf_ratio_per_phase": {k: di["phases"][k]["tf_s"] / ls["phases"][k]["tf_s"] for k in ls["phases"]},
        "wall_ratio": di["wall_s"] / ls["wall_s"],
    }
    spec, c, bc, guess = cl[0]
    result["dig_finite_differences"] = {}
    from dataclasses import replace

    for n in sorted({8, opts.control_points, 12}):
        o = replace(opts, control_points=n)
        wall, res = fd_dig(spec, c, bc, guess, o)
        prob = _Problem(c, bc, o, o.samples)
        x0 = _initial_x(prob, spec.tf, guess)
        t0 = time.perf_counter()
        bare = _slsqp_min_torque(prob, x0, spec.tf, o, "dig")
        bare_wall = time.perf_counter() - t0
        an = ep.solve_min_torque(c, bc, spec.tf, options=o, guess=guess, phase="dig")
        result["dig_finite_differences"][f"control_points_{n}"] = {
            "decision_variables": (n - 6) * model.na,
            "fd_wall_s": wall,
            "fd_iterations": int(res.nit),
            "fd_objective_on_opt_grid": float(res.fun),
            "fd_slsqp_success": bool(res.success),
            "analytic_slsqp_wall_s": bare_wall,
            "analytic_slsqp_iterations": int(bare.nit),
            "analytic_slsqp_objective_on_opt_grid": float(bare.fun),
            "speedup_analytic_over_fd": wall / bare_wall,
            "analytic_full_solve_wall_s": an.solve_time,
            "analytic_full_solve_iterations": an.iterations,
            "analytic_full_solve_objective_dense": an.objective,
            "analytic_full_solve_success": an.success,
            "analytic_full_solve_message": an.message,
        }
    result["targets"] = {
        "min_torque_phase_max_s": 1.0,
        "min_time_cycle_max_s": 10.0,
        "analytic_over_fd_min_speedup": 10.0,
    }
    write_result(result, args.out)


if __name__ == "__main__":
    main()
