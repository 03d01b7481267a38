"""Benchmark of the planner (issues 5 and 11), all in one run on this machine.

Writes ``benchmarks/results/bench_planner.json`` (or ``--out``) with the
machine record and, for the default script (``models/excavator_30t/cycle.toml``):

* ``first_call``: the first solve of a process (numba kernels loaded or
  compiled, imports), kept out of the figures below;
* ``min_torque``: a minimum-torque solve of each phase at the script's
  durations (lift and dump with a full bucket): median wall time of
  ``--repeat`` runs, SLSQP iterations, objective, success;
* ``min_time``: the cycle by the line search (bracketed by the direct
  formulation, which it runs itself) and by the direct formulation, as
  :func:`~excavator_pin.cycle.plan_cycle` runs them: median wall, cycle
  duration, per phase tf, success and message;
* ``blas_threads``: the same two cycles with the BLAS libraries left at the
  process default (``blas_threads = 0``; 2 threads on a 2-core machine)
  against one thread (the default), in the same run;
* ``screening``: the direct cycle and the minimum-torque phases with every
  constraint row passed to SLSQP (``screen = -inf``) against the screened
  default: wall time and the results of both;
* ``between_samples``: the minimum-torque phases and both cycles the way
  they were solved before (``rate_hull = 0``: flow and speed rows on the
  samples with the margin; ``add_samples = 0``: a re-check failure doubles
  the grid) against the default (those rows on the rate spline's refined
  control points; samples added where the re-check failed), in the same run;
* ``warm_resolve``: the minimum-torque phases and the direct cycle with a
  repeated solve (samples added, grid refined) starting SLSQP from the
  identity (``planner.WARM_RESOLVE = False``, as before) against the default
  (from the BFGS matrix the converged solve ended with), interleaved in the
  same run: CPU medians, iterations, objectives and durations;
* ``line_search_second_direct``: the line search with only the direct solve
  from the script's start in its bracket (``search.COLD_DIRECT = None``, the
  cold start then a start of every judged duration) against the default
  (a second direct solve from the cold start), interleaved: CPU, iterations
  per phase, durations;
* ``dig_finite_differences``: the minimum-torque dig by bare SLSQP runs with
  analytic gradients, with SciPy's 2-point finite differences of the
  objective and of the constraints (the target's measure, as before) and with
  forward differences sharing one evaluation per perturbed point between the
  objective and the constraints (the stronger baseline); same start, same
  grid, same constraint rows (those screened at the start), at 8, 10
  (default) and 12 control points;
* ``growth``: minimum-torque solve time (median) and time per SLSQP iteration
  against the control points (8-24, 31 samples) and the samples (31-121, 10
  control points) for the dig and the lift, with the fitted exponent of
  time per iteration (log-log slope).

``--scenarios`` instead runs the suite ``benchmarks/scenarios/*.toml`` (truck
placements, digs, slopes, soils): per script the cycle by the line search
and by the direct formulation, their walls and the ratio of the durations,
and, for comparison, the cycle by the paper's search without the direct
bracket (``solve_min_time(direct=False)``, one run),
written to ``benchmarks/results/bench_planner_scenarios.json`` with a
Markdown table (``table``). Each cycle is planned with a freshly loaded
model, so that no figure depends on what ran before it in the process (an
earlier dynamics engine left a 1e-12 N round-off difference after a payload
phase, enough to steer SLSQP elsewhere; the current one repeats exactly).

``--hydraulics table1`` (or ``circuit``) plans every phase with that
hydraulic model instead of the machine's ``[hydraulics] model`` (the shipped
30 t machine: ``circuit``, since issue 13; the issue-11 targets were set on
``table1``), written to ``bench_planner_table1.json`` /
``bench_planner_scenarios_table1.json`` unless ``--out`` says otherwise.

Run: ``python benchmarks/bench_planner.py [--repeat 5] [--hydraulics table1]`` and
``python benchmarks/bench_planner.py --scenarios``.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

import excavator_pin as ep

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_result

from excavator_pin.cycle import load_script, phase_client, plan_cycle
from excavator_pin.spline import BoundaryConditions
from excavator_pin.transcription import _initial_x, _Problem, blas_threads

HERE = Path(__file__).resolve().parent
TARGETS = {
    "min_time_line_search_cycle_wall_max_s": 2.0,
    "min_time_direct_cycle_wall_max_s": 0.5,
    "min_torque_phase_wall_max_s": 0.1,
    "analytic_over_fd_min_speedup": 10.0,
    "line_search_over_direct_max_ratio": 1.01,
}


HYDRAULICS: list[str] = []  # the hydraulic model every script of this process is planned with ([] = its own)


def use_hydraulics(name: str) -> None:
    """Every script of this process plans with hydraulics ``name`` ("table1" or "circuit")."""
    HYDRAULICS[:] = [name]


def script_of(model, path=None):
    """The motion script at ``path`` (None = the model's default), with the hydraulics of :func:`use_hydraulics`."""
    script = load_script(model, path)
    return replace(script, hydraulics=HYDRAULICS[0]) if HYDRAULICS else script


def hydraulics_used() -> str:
    """The hydraulic model the phase clients of this process use (of the default model's dig)."""
    model = ep.load_model()
    script = script_of(model)
    spec = script.phases[0]
    return phase_client(model, spec.name, script, spec.start, spec.end).hydraulics


def clients(model, script):
    """Each phase's client with a full bucket for lift and dump (the default script's poses)."""
    payload = model.bucket.capacity * script.soil.gamma
    out = []
    for spec in script.phases:
        c = phase_client(model, spec.name, script, spec.start, spec.end, payload=payload, limits=spec.limits)
        guess = spec.guess()
        out.append((spec, c, BoundaryConditions(spec.start, spec.end), guess))
    return out


CPU = {}  # id of a record -> CPU times, see median_run


def median_run(fn, repeat: int):
    """(median wall s, all walls, last result) of ``fn()`` run ``repeat`` times; CPU times in ``CPU[id(walls)]``.

    The CPU time of this process is reported beside the wall time: on a machine shared with other jobs
    (see ``load_average`` in the record) it is the better estimate of the wall time on an idle one.
    """
    walls, cpus, out = [], [], None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    CPU[id(walls)] = cpus
    return statistics.median(walls), walls, out


def cycle_record(r, wall, walls, cpus) -> dict:
    return {
        "cycle_s": r.duration,
        "wall_s": wall,
        "walls_s": walls,
        "cpu_s": statistics.median(cpus),
        "cpus_s": cpus,
        "iterations": sum(p.iterations for p in r.phases),
        "all_success": r.success,
        "phases": {
            p.phase: {
                "tf_s": p.tf,
                "wall_s": p.solve_time,
                "iterations": p.iterations,
                "success": p.success,
                "active": p.active_constraints,
                "message": p.message,
            }
            for p in r.phases
        },
    }


def plan(script_path, mode: str, options=None):
    """plan_cycle with a fresh model (see the module docstring) and optional planner options."""
    model = ep.load_model()
    script = script_of(model, script_path)
    if options is not None:
        script = replace(script, options=replace(script.options, **options))
    t0, c0 = time.perf_counter(), time.process_time()
    r = plan_cycle(model, script, mode)
    return r, time.perf_counter() - t0, time.process_time() - c0


def timed_cycle(script_path, mode: str, repeat: int, options=None) -> dict:
    walls, cpus, r = [], [], None
    for _ in range(repeat):
        r, w, c = plan(script_path, mode, options)
        walls.append(w)
        cpus.append(c)
    return cycle_record(r, statistics.median(walls), walls, cpus)


def bare_dig(spec, client, bc, guess, opts, gradients: str):
    """One bare SLSQP run of the minimum-torque dig on the rows screened at the start (no repeats).

    ``gradients``: "analytic" (values with derivatives at every point, as the planner's converging
    runs), "scipy-fd" (SciPy's 2-point differences of the objective and of the constraints, each on
    its own: 2 n + 1 plain evaluations per iteration) or "shared-fd" (forward differences, one plain
    evaluation per perturbed point serving the objective and the constraints: n + 1).
    """
    prob = _Problem(client, bc, opts, opts.samples)
    tf = spec.tf
    x0 = _initial_x(prob, tf, guess)
    e0 = prob.evaluate(x0, tf, False)
    rows = np.flatnonzero((e0["ratio"] >= opts.screen) | e0["is_global"])
    prob.select(rows)
    limit = 1.0 - opts.margin
    kw = {"method": "SLSQP", "bounds": prob.bounds(), "options": {"maxiter": opts.maxiter, "ftol": opts.ftol}}
    fd_cache: dict = {}

    def shared(x):
        key = x.tobytes()
        if key not in fd_cache:
            e = prob.evaluate(x, tf, False)
            f0, c0 = e["J"], e["ratio"][rows]
            h = 1.49e-8 * np.maximum(1.0, np.abs(x))
            gJ, gC = np.empty(len(x)), np.empty((len(rows), len(x)))
            for i in range(len(x)):
                xi = x.copy()
                xi[i] += h[i]
                ei = prob.evaluate(xi, tf, False)
                gJ[i], gC[:, i] = (ei["J"] - f0) / h[i], (ei["ratio"][rows] - c0) / h[i]
            fd_cache.clear()
            fd_cache[key] = (gJ, gC)
        return fd_cache[key]

    d = gradients == "analytic"
    cons = {"type": "ineq", "fun": lambda x: limit - prob.evaluate(x, tf, d)["ratio"][rows]}
    jac = None
    if gradients == "analytic":
        jac = lambda x: prob.evaluate(x, tf, True)["dJ"]  # noqa: E731
        cons["jac"] = lambda x: -prob.evaluate(x, tf, True)["dratio"]
    elif gradients == "shared-fd":
        jac = lambda x: shared(x)[0]  # noqa: E731
        cons["jac"] = lambda x: -shared(x)[1]
    t0 = time.perf_counter()
    with blas_threads(opts.blas_threads):
        res = minimize(lambda x: prob.evaluate(x, tf, d)["J"], x0, jac=jac, constraints=[cons], **kw)
    return time.perf_counter() - t0, res, len(rows), len(e0["ratio"])


def finite_differences(cl, opts) -> dict:
    spec, c, bc, guess = cl[0]
    out = {}
    for n in sorted({8, opts.control_points, 12}):
        o = replace(opts, control_points=n)
        runs = {g: bare_dig(spec, c, bc, guess, o, g) for g in ("scipy-fd", "shared-fd", "analytic")}
        full = ep.solve_min_torque(c, bc, spec.tf, options=o, guess=guess, phase="dig")
        rows, total = runs["analytic"][2:]
        rec = {
            "decision_variables": (n - 6) * c.na,
            "constraint_rows": f"{rows} of {total} (screened at the start, the same for all three)",
        }
        for g, (wall, res, _, _) in runs.items():
            rec[g] = {
                "wall_s": wall,
                "iterations": int(res.nit),
                "objective_on_opt_grid": float(res.fun),
                "slsqp_success": bool(res.success),
            }
        an = runs["analytic"][0]
        rec["speedup_analytic_over_scipy_fd"] = runs["scipy-fd"][0] / an
        rec["speedup_analytic_over_shared_fd"] = runs["shared-fd"][0] / an
        rec["analytic_full_solve"] = {
            "wall_s": full.solve_time,
            "iterations": full.iterations,
            "objective_dense": full.objective,
            "success": full.success,
        }
        out[f"control_points_{n}"] = rec
    return out


def min_torque_phases(cl, opts, repeat: int) -> dict:
    out = {}
    for spec, c, bc, guess in cl:
        wall, walls, r = median_run(
            lambda spec=spec, c=c, bc=bc, guess=guess: ep.solve_min_torque(
                c, bc, spec.tf, options=opts, guess=guess, phase=spec.name
            ),
            repeat,
        )
        out[spec.name] = {
            "tf_s": spec.tf,
            "wall_s": wall,
            "walls_s": walls,
            "cpu_s": statistics.median(CPU[id(walls)]),
            "iterations": r.iterations,
            "objective": r.objective,
            "success": r.success,
            "uniform_grid_samples": r._samples,
            "added_samples": len(r.added_samples),
            "message": r.message,
        }
    return out


def warm_resolve(cl, opts, repeat: int) -> dict:
    """Repeated solves from the identity (``planner.WARM_RESOLVE = False``) against the default, interleaved."""
    import excavator_pin.planner as planner

    default = planner.WARM_RESOLVE
    out: dict = {"min_torque": {}, "direct_cycle": {}}
    try:
        for spec, c, bc, guess in cl:
            rec = {}
            for _ in range(repeat):
                for warm in (False, True):
                    planner.WARM_RESOLVE = warm
                    c0 = time.process_time()
                    r = ep.solve_min_torque(c, bc, spec.tf, options=opts, guess=guess, phase=spec.name)
                    d = rec.setdefault("warm" if warm else "identity", {"cpu_s": []})
                    d["cpu_s"].append(time.process_time() - c0)
                    d.update(iterations=r.iterations, objective=r.objective, success=r.success)
            for d in rec.values():
                d["cpu_median_s"] = statistics.median(d["cpu_s"])
            out["min_torque"][spec.name] = rec
        for warm in (False, True):
            planner.WARM_RESOLVE = warm
            rec = timed_cycle(None, "min-time-direct", repeat)
            out["direct_cycle"]["warm" if warm else "identity"] = {
                "cpu_s": rec["cpu_s"],
                "cycle_s": rec["cycle_s"],
                "iterations": {k: v["iterations"] for k, v in rec["phases"].items()},
                "all_success": rec["all_success"],
            }
    finally:
        planner.WARM_RESOLVE = default
    return out


def second_direct(repeat: int) -> dict:
    """The line search with one direct solve in its bracket (``search.COLD_DIRECT = None``: the cold start
    a start of every judgement instead) against the default two, interleaved: CPU, iterations, durations."""
    import excavator_pin.search as search

    default = search.COLD_DIRECT
    out: dict = {"cold_direct": default}
    try:
        for _ in range(repeat):
            for name, value in (("one_direct", None), ("two_directs", default)):
                search.COLD_DIRECT = value
                r, w, c = plan(None, "min-time")
                d = out.setdefault(name, {"cpu_s": [], "wall_s": []})
                d["cpu_s"].append(c)
                d["wall_s"].append(w)
                d.update(
                    cycle_s=r.duration,
                    all_success=r.success,
                    iterations={p.phase: p.iterations for p in r.phases},
                    tf_s={p.phase: p.tf for p in r.phases},
                )
    finally:
        search.COLD_DIRECT = default
    for name in ("one_direct", "two_directs"):
        out[name]["cpu_median_s"] = statistics.median(out[name]["cpu_s"])
        out[name]["iterations_total"] = sum(out[name]["iterations"].values())
    return out


def slope(xs, ys) -> float:
    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


def growth(cl, opts, repeat: int) -> dict:
    """Min-torque solve time against control points and samples (fixed grid: refine = 0)."""
    out = {}
    for spec, c, bc, guess in (cl[0], cl[1]):
        rec = {"control_points": {}, "samples": {}}
        for key, values, field in (("control_points", (8, 10, 12, 16, 20, 24), "control_points"),
                                   ("samples", (31, 61, 91, 121), "samples")):  # fmt: skip
            for v in values:
                o = replace(opts, refine=0, **{field: v})
                wall, walls, r = median_run(
                    lambda o=o, spec=spec, c=c, bc=bc, guess=guess: ep.solve_min_torque(
                        c, bc, spec.tf, options=o, guess=guess, phase=spec.name
                    ),
                    repeat,
                )
                rec[key][str(v)] = {
                    "wall_s": wall,
                    "cpu_s": statistics.median(CPU[id(walls)]),
                    "iterations": r.iterations,
                    "wall_per_iteration_ms": 1e3 * wall / max(r.iterations, 1),
                    "cpu_per_iteration_ms": 1e3 * statistics.median(CPU[id(walls)]) / max(r.iterations, 1),
                    "objective": r.objective,
                    "success": r.success,
                }
            xs = [float(k) for k in rec[key]]
            rec[f"{key}_exponent_of_time_per_iteration"] = slope(
                xs, [v["wall_per_iteration_ms"] for v in rec[key].values()]
            )
            rec[f"{key}_exponent_of_time"] = slope(xs, [v["wall_s"] for v in rec[key].values()])
            rec[f"{key}_exponent_of_cpu_per_iteration"] = slope(
                xs, [v["cpu_per_iteration_ms"] for v in rec[key].values()]
            )
            rec[f"{key}_exponent_of_cpu"] = slope(xs, [v["cpu_s"] for v in rec[key].values()])
        out[spec.name] = rec
    return out


def unbracketed(path) -> dict:
    """The cycle by the paper's search alone (``solve_min_time(direct=False)``), for comparison."""
    import functools

    import excavator_pin.cycle as cycle

    original = cycle.solve_min_time
    cycle.solve_min_time = functools.partial(original, direct=False)
    try:
        r, w, c = plan(path, "min-time")
    finally:
        cycle.solve_min_time = original
    return cycle_record(r, w, [w], [c])


def scenarios(repeat: int) -> dict:
    rows, out = [], {}
    for path in sorted((HERE / "scenarios").glob("*.toml")):
        note = path.read_text().splitlines()[0].split(": ", 1)[-1].rstrip(".")
        ls = timed_cycle(path, "min-time", repeat)
        di = timed_cycle(path, "min-time-direct", repeat)
        alone = unbracketed(path)
        ratio = ls["cycle_s"] / di["cycle_s"]
        out[path.stem] = {
            "description": note,
            "line_search": ls,
            "direct": di,
            "line_search_over_direct": ratio,
            "paper_search_without_the_bracket": alone,
        }
        flags = []
        for name, rec in (("line search", ls), ("direct", di)):
            bad = [k for k, p in rec["phases"].items() if not p["success"]]
            if bad:
                flags.append(f"{name} FAILED ({', '.join(bad)})")
        bad = "" if alone["all_success"] else " (failed)"
        rows.append(
            f"| {path.stem} | {note} | {ls['cycle_s']:.3f} | {ls['wall_s']:.2f} | {di['cycle_s']:.3f} | "
            f"{di['wall_s']:.2f} | {ratio:.4f} | {'; '.join(flags) or 'both succeed'} | {alone['cycle_s']:.3f}{bad} |"
        )
        print(rows[-1], flush=True)
    ratios = [v["line_search_over_direct"] for v in out.values()]
    head = (
        "| script | scenario | line search cycle (s) | wall (s) | direct cycle (s) | wall (s) | ratio | status "
        "| paper's search alone (s) |\n"
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | --- | ---: |"
    )
    return {
        "scenarios": out,
        "max_line_search_over_direct": max(ratios),
        "all_success": all(v[m]["all_success"] for v in out.values() for m in ("line_search", "direct")),
        "table": "\n".join([head, *rows]),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--out", default=None, help="output JSON (default benchmarks/results/bench_planner[_scenarios].json)"
    )
    p.add_argument("--repeat", type=int, default=5, help="runs per timing (the median is reported)")
    p.add_argument("--scenarios", action="store_true", help="run the scenario suite instead")
    p.add_argument(
        "--hydraulics",
        choices=("model", "table1", "circuit"),
        default="model",
        help="hydraulic model of every phase (default: the machine's [hydraulics] model)",
    )
    args = p.parse_args()
    suffix = ""
    if args.hydraulics != "model":
        use_hydraulics(args.hydraulics)
        suffix = "_" + args.hydraulics
    t0, c0 = time.perf_counter(), time.process_time()
    load = {"start": os.getloadavg()}
    model = ep.load_model()
    script = script_of(model)
    opts = script.options
    cl = clients(model, script)
    spec, c, bc, guess = cl[0]
    ep.solve_min_torque(c, bc, spec.tf, options=opts, guess=guess, phase=spec.name)
    first = {"first_solve_wall_s": time.perf_counter() - t0, "note": "model load, imports and numba kernels"}
    if args.scenarios:
        result = {"benchmark": "bench_planner --scenarios", "first_call": first, "repeat": args.repeat}
        result.update(scenarios(args.repeat))
        result["load_average"] = {**load, "end": os.getloadavg(), "note": "1, 5, 15 min; cpus in machine"}
        result["targets"] = {"line_search_over_direct_max_ratio": 1.01, "both_succeed": True}
        result["hydraulics"] = hydraulics_used()
        share = (time.process_time() - c0) / (time.perf_counter() - t0)
        out = args.out or HERE / "results" / f"bench_planner_scenarios{suffix}.json"
        write_result(result, out, load["start"], share)
        return
    result = {"benchmark": "bench_planner", "options": opts.__dict__, "first_call": first, "repeat": args.repeat}
    result["min_torque"] = min_torque_phases(cl, opts, args.repeat)
    ls = timed_cycle(None, "min-time", args.repeat)
    di = timed_cycle(None, "min-time-direct", args.repeat)
    result["min_time"] = {
        "line_search": ls,
        "direct": di,
        "line_search_over_direct_cycle": ls["cycle_s"] / di["cycle_s"],
    }
    n = max(3, args.repeat // 2)
    threaded = {
        "line_search": timed_cycle(None, "min-time", n, {"blas_threads": 0}),
        "direct": timed_cycle(None, "min-time-direct", n, {"blas_threads": 0}),
    }
    result["blas_threads"] = {
        "note": "blas_threads = 0: the process default of the BLAS libraries (see machine.cpus)",
        **{
            k: {
                "wall_1_thread_s": result["min_time"][k]["wall_s"],
                "wall_default_threads_s": v["wall_s"],
                "slowdown_with_threads": v["wall_s"] / result["min_time"][k]["wall_s"],
                "cycle_s_default_threads": v["cycle_s"],
            }
            for k, v in threaded.items()
        },
    }
    unscreened = replace(opts, screen=-math.inf)
    full_direct = timed_cycle(None, "min-time-direct", n, {"screen": -math.inf})
    full_mt = min_torque_phases(cl, unscreened, n)
    result["screening"] = {
        "screen": opts.screen,
        "direct_cycle": {
            "wall_screened_s": di["wall_s"],
            "wall_all_rows_s": full_direct["wall_s"],
            "cycle_s_screened": di["cycle_s"],
            "cycle_s_all_rows": full_direct["cycle_s"],
            "phases_tf_all_rows": {k: v["tf_s"] for k, v in full_direct["phases"].items()},
        },
        "min_torque": {
            k: {
                "wall_screened_s": result["min_torque"][k]["wall_s"],
                "wall_all_rows_s": v["wall_s"],
                "objective_screened": result["min_torque"][k]["objective"],
                "objective_all_rows": v["objective"],
                "success_all_rows": v["success"],
            }
            for k, v in full_mt.items()
        },
    }
    before = {"rate_hull": 0, "add_samples": 0}
    old_mt = min_torque_phases(cl, replace(opts, **before), n)
    old_ls = timed_cycle(None, "min-time", n, before)
    old_di = timed_cycle(None, "min-time-direct", n, before)
    result["between_samples"] = {
        "before": before,
        "min_torque": {
            k: {
                "wall_default_s": result["min_torque"][k]["wall_s"],
                "wall_before_s": v["wall_s"],
                "iterations_default": result["min_torque"][k]["iterations"],
                "iterations_before": v["iterations"],
                "objective_default": result["min_torque"][k]["objective"],
                "objective_before": v["objective"],
                "message_before": v["message"],
            }
            for k, v in old_mt.items()
        },
        "cycles": {
            name: {
                "wall_default_s": new["wall_s"],
                "wall_before_s": old["wall_s"],
                "cycle_default_s": new["cycle_s"],
                "cycle_before_s": old["cycle_s"],
                "phases_tf_default": {k: v["tf_s"] for k, v in new["phases"].items()},
                "phases_tf_before": {k: v["tf_s"] for k, v in old["phases"].items()},
                "success_before": old["all_success"],
            }
            for name, new, old in (("line_search", ls, old_ls), ("direct", di, old_di))
        },
    }
    result["warm_resolve"] = warm_resolve(cl, opts, n)
    result["line_search_second_direct"] = second_direct(n)
    result["dig_finite_differences"] = finite_differences(cl, opts)
    result["growth"] = growth(cl, opts, max(3, args.repeat // 2))
    fd = result["dig_finite_differences"][f"control_points_{opts.control_points}"]
    result["targets"] = {
        **TARGETS,
        "met": {
            "line_search_wall": ls["wall_s"] <= TARGETS["min_time_line_search_cycle_wall_max_s"],
            "direct_wall": di["wall_s"] <= TARGETS["min_time_direct_cycle_wall_max_s"],
            "min_torque_phase_wall": {
                k: v["wall_s"] <= TARGETS["min_torque_phase_wall_max_s"] for k, v in result["min_torque"].items()
            },
            "fd_speedup_at_default": fd["speedup_analytic_over_scipy_fd"] >= TARGETS["analytic_over_fd_min_speedup"],
            "line_search_within_1_percent_of_direct": result["min_time"]["line_search_over_direct_cycle"]
            <= TARGETS["line_search_over_direct_max_ratio"],
        },
    }
    result["total_benchmark_wall_s"] = time.perf_counter() - t0
    result["load_average"] = {**load, "end": os.getloadavg(), "note": "1, 5, 15 min; cpus in machine"}
    result["hydraulics"] = hydraulics_used()
    share = (time.process_time() - c0) / (time.perf_counter() - t0)
    write_result(result, args.out or HERE / "results" / f"bench_planner{suffix}.json", load["start"], share)


if __name__ == "__main__":
    main()
