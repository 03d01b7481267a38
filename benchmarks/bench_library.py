"""Benchmark of the motion library (issue 14): a build on 2 workers, then held-out queries.

1. Build: ``excavator-pin library build`` of a 3 x 3 x 3 grid (dig_x x dig_depth x truck_swing; truck
   distance 6 m, loam) in the modes ``--modes`` (default min-time-direct and min-time) on a local Dask
   cluster of 2 workers (as the CLI does: :func:`~excavator_pin.librarybuild.build_library`), then the
   fit. Recorded: wall time, plans per second per worker, per-plan wall and CPU time on the workers, the
   cost of a 10,000-plan library on N workers at that per-plan cost.
2. Queries: ``--queries`` (default 30) task parameters drawn uniformly (seed ``--seed``) inside the
   grid's box, none on a grid point. Per query and mode, in this process after a warm-up plan:

   * the query time of :meth:`MotionLibrary.query` (generation with the task's script and the dense
     re-check of every constraint), measured before anything else runs on the held-out tasks, in 3
     passes over all of them, each task once per pass with the caches that hold per-task values emptied
     before the call (the poses' inverse kinematics, the truck's placement check, the dig's client of
     that grade: what a new task costs; :func:`_fresh`; a task's best pass and its first call alone;
     passes, not 3 calls in a row, so that a few seconds in which this VM runs slow do not set all of a
     task's calls), then 3 passes with those caches filled; CPU and wall times, the load average, and a
     fixed numpy workload's CPU time before each pass (``query_reference_ms``: the machine's speed
     beside the figures); and the generator alone (parameters -> control points and durations);
   * whether the generated motion already holds every limit on the re-check grid, and its largest ratio;
     the query with ``dense=True`` (the re-check on the grid the nearest plans needed): CPU time, verdict;
   * ``retime=True``: the phases that break a limit slowed down until every limit holds: time, whether
     it holds then, the duration's gap to the cold plan;
   * polish (``polish=True``: the planner warm-started from it on the nearest plans' grid,
     :mod:`excavator_pin.librarypolish`; what each phase solved is recorded) and a cold plan of the same script
     (:func:`~excavator_pin.cycle.plan_cycle`): wall and CPU times (the speed-up is of CPU times, which
     other jobs on the machine inflate less than wall times), success, durations and the gap
     ``polished / cold - 1``; and the generated duration's gap to the cold plan. The polish starts SLSQP
     from the nearest training plans' final BFGS matrix (``--hessian-neighbours``, default
     :data:`~excavator_pin.librarypolish.HESSIAN_NEIGHBOURS`; 0 = none: ``POLISH_SCALE`` times the identity,
     100 I), its eigenvalues raised to at least ``POLISH_SCALE``; the same polish without the neighbours'
     matrices (100 I; the JSON's ``identity_*`` keys) is measured beside it (CPU, iterations;
     ``--no-identity`` skips it). The three run in
     ``--repeat`` rounds (default 3), interleaved, and each one's best round counts (the same result each
     round): this VM's speed drifts by up to 1.7x over seconds, which set single timings apart by 5 %.

Writes ``benchmarks/results/bench_library.json`` (with the machine record and the load average before
and after) and prints a Markdown table. The library is kept in ``--libdir`` (default a temporary folder).

Run: ``python benchmarks/bench_library.py [--queries 30] [--modes min-time-direct min-time]
[--hessian-neighbours 1] [--no-identity]`` (``--queries 5`` while developing).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_result

from excavator_pin import librarypolish
from excavator_pin.cycle import plan_cycle
from excavator_pin.library import MotionLibrary
from excavator_pin.librarybuild import LibraryError, build_library
from excavator_pin.libraryspec import load_spec
from excavator_pin.screening import blas_threads

GRID = {
    "dig_x": [7.0, 7.3, 7.6],
    "dig_depth": [0.6, 0.8, 1.0],
    "truck_swing": [1.2, 1.4, 1.5708],
}


def _spec(folder: Path, modes: list[str]) -> Path:
    lines = [f"modes = {json.dumps(modes)}", "[grid]"]
    lines += [f"{k} = {v}" for k, v in GRID.items()]
    lines.append('soil = ["loam"]')
    p = folder / "spec.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


def _held_out(n: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = {k: float(rng.uniform(min(v), max(v))) for k, v in GRID.items()}
        if not any(np.isclose(q[k], v).any() for k, v in GRID.items()):
            out.append({k: round(x, 4) for k, x in q.items()})
    return out


def _build_costs(lib: MotionLibrary) -> dict:
    """Per mode, from the index: mean wall and CPU time per plan on its worker (each worker's first plan,
    its warm-up, left out) and what 10,000 plans cost on N workers at that CPU time."""
    seen, out = set(), {}
    for e in lib.entries.values():  # in the order they finished
        if e.get("wall_s") is None:
            continue
        first = e["worker"] not in seen
        seen.add(e["worker"])
        if first:
            continue
        m = out.setdefault(e["mode"], {"plans": 0, "wall": 0.0, "cpu": 0.0})
        m["plans"] += 1
        m["wall"] += e["wall_s"]
        m["cpu"] += e["cpu_s"]
    return {
        mode: {
            "plans": m["plans"],
            "mean_plan_wall_s": m["wall"] / m["plans"],
            "mean_plan_cpu_s": m["cpu"] / m["plans"],
            "cost_10000_plans_cpu_s": {str(w): 10_000 * m["cpu"] / m["plans"] / w for w in (2, 16, 64, 256)},
        }
        for mode, m in out.items()
    }


def _depth_effect(lib: MotionLibrary, mode: str) -> dict:
    """Whether dig_depth (the dig's grade) changes the plans: per (dig_x, truck_swing) of the library,
    the successful plans' durations over dig_depth; counted as changed when they differ by > 1 ms."""
    groups: dict = {}
    for e in lib.entries.values():
        if e["mode"] == mode and e["success"]:
            p = e["params"]
            groups.setdefault((p["dig_x"], p["truck_swing"]), {})[p["dig_depth"]] = e["duration_s"]
    multi = {k: v for k, v in groups.items() if len(v) > 1}
    changed = sum(max(v.values()) - min(v.values()) > 1e-3 for v in multi.values())
    return {
        "groups": len(multi),
        "changed_by_dig_depth": changed,
        "durations": {f"dig_x {k[0]}, truck_swing {k[1]}": v for k, v in sorted(multi.items())},
    }


def _fresh(lib: MotionLibrary) -> None:
    """Empty what a query caches per task value (the poses' inverse kinematics and bucket angles, the truck's
    placement check and Truck, the dig's client, whose limits carry the task's grade), so that the next query
    costs what a new task costs; the other phases' clients (per soil and limits, shared by all tasks) stay."""
    lib._tasks.forget()
    lib._trucks.clear()
    for key in [k for k in lib._clients if k[0] == "dig"]:
        del lib._clients[key]


#: the passes over the held-out tasks of the query timing (each task once per pass; its best pass counts)
QUERY_PASSES = 3


def _reference_ms() -> float:
    """CPU time (ms) of a fixed single-threaded numpy workload (30 products of 120 x 120 matrices): how fast
    the machine runs at that moment (this VM's speed drifts by up to 1.5x over seconds to minutes)."""
    a = np.random.default_rng(0).standard_normal((120, 120))
    with blas_threads(1):  # one thread, as the queries: no pool left spinning into the next figure
        c = time.process_time()
        for _ in range(30):
            a @ a
        return 1e3 * (time.process_time() - c)


def _query_times(lib: MotionLibrary, queries: list[dict], mode: str) -> tuple[dict, list[float]]:
    """Per held-out task (key: its parameters as JSON), CPU and wall times (s), after a warm-up of the mode's
    path (the first 3 tasks queried once: a process's first query imports and fills caches): ``first`` its
    call in the first pass (after :func:`_fresh`), ``new`` the best of its :data:`QUERY_PASSES` calls, each
    after :func:`_fresh` in a pass of its own over all tasks (what a new task costs; the passes are some
    seconds apart, so that a stretch of seconds in which the machine runs slow does not set all of a task's
    calls), ``best`` likewise with the task's caches filled; None for a task refused (outside the hull).
    Returned with the list of :func:`_reference_ms` before each pass (the machine's speed beside the
    figures)."""
    for q in queries[:3]:
        try:
            lib.query(**q, mode=mode)
        except LibraryError:
            pass
    keys = [json.dumps(q, sort_keys=True) for q in queries]
    new: dict = {k: [] for k in keys}
    best: dict = {k: [] for k in keys}
    refused: set = set()
    reference = []
    for fresh, into in ((True, new), (False, best)):
        for _ in range(QUERY_PASSES):
            reference.append(_reference_ms())
            for k, q in zip(keys, queries):
                if k in refused:
                    continue
                if fresh:
                    _fresh(lib)
                t, c = time.perf_counter(), time.process_time()
                try:
                    lib.query(**q, mode=mode)
                except LibraryError:
                    refused.add(k)
                    continue
                into[k].append((time.perf_counter() - t, time.process_time() - c))
    out: dict = {}
    for k in keys:
        if k in refused or not new[k]:
            out[k] = None
            continue
        out[k] = {
            "first_s": new[k][0][0],
            "first_cpu_s": new[k][0][1],
            "new_s": min(w for w, _ in new[k]),
            "new_cpu_s": min(c for _, c in new[k]),
            "best_s": min(w for w, _ in best[k]),
            "best_cpu_s": min(c for _, c in best[k]),
        }
    return out, reference


def _query_only(lib: MotionLibrary, queries: list[dict], args) -> int:
    """The query pass alone (``--query-only``): per mode the new-task and best-of-3 times, written to ``--out``."""
    out = {"command": "python benchmarks/bench_library.py " + " ".join(sys.argv[1:]), "per_mode": {}}
    out["code"] = os.environ.get("BENCH_CODE", "the working tree")
    lines = [
        "| mode | tasks | new task CPU (best of 3 passes) median / p95 / max | first call CPU median / p95 "
        "| caches filled CPU median / p95 | new task wall median / p95 |"
    ]
    lines.append("|---|---|---|---|---|---|")
    for mode in args.modes:
        load0 = os.getloadavg()
        times, reference = _query_times(lib, queries, mode)
        rows = [r for r in times.values() if r is not None]
        load1 = os.getloadavg()
        ms = {k: [1e3 * r[k] for r in rows] for k in ("new_cpu_s", "first_cpu_s", "best_cpu_s", "new_s")}
        m = {
            "tasks": len(rows),
            "new_cpu_ms": [statistics.median(ms["new_cpu_s"]), _pct(ms["new_cpu_s"], 95), max(ms["new_cpu_s"])],
            "first_cpu_ms": [statistics.median(ms["first_cpu_s"]), _pct(ms["first_cpu_s"], 95)],
            "best_cpu_ms": [statistics.median(ms["best_cpu_s"]), _pct(ms["best_cpu_s"], 95)],
            "new_wall_ms": [statistics.median(ms["new_s"]), _pct(ms["new_s"], 95)],
            "load_average": [load0, load1],
            "reference_ms": reference,
            "rows": rows,
        }
        out["per_mode"][mode] = m
        n, f, b, w = m["new_cpu_ms"], m["first_cpu_ms"], m["best_cpu_ms"], m["new_wall_ms"]
        lines.append(
            f"| {mode} | {m['tasks']} | {n[0]:.1f} / {n[1]:.1f} / {n[2]:.1f} ms | {f[0]:.1f} / {f[1]:.1f} ms "
            f"| {b[0]:.1f} / {b[1]:.1f} ms | {w[0]:.1f} / {w[1]:.1f} ms |"
        )
    out["table"] = "\n".join(lines)
    write_result(out, args.out)
    print("\n".join(lines))
    return 0


def _without_matrices(fn):
    """``fn()`` with the polish's start matrices not taken from the neighbours (``HESSIAN_NEIGHBOURS`` = 0)."""
    k, librarypolish.HESSIAN_NEIGHBOURS = librarypolish.HESSIAN_NEIGHBOURS, 0
    try:
        return fn()
    finally:
        librarypolish.HESSIAN_NEIGHBOURS = k


def _pct(xs, p):
    return float(np.percentile(xs, p)) if xs else None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--queries", type=int, default=30)
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--modes", nargs="+", default=["min-time-direct", "min-time"])
    ap.add_argument("--libdir", default=None, help="library folder (default: a temporary one; resumed if it exists)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_library.json"))
    ap.add_argument(
        "--hessian-neighbours",
        type=int,
        default=librarypolish.HESSIAN_NEIGHBOURS,
        help="a polish starts SLSQP from the mean BFGS matrix of this many nearest training plans (0: none, 100 I)",
    )
    ap.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="rounds of polish and cold plan per task (interleaved; each one's best round counts)",
    )
    ap.add_argument(
        "--no-identity",
        action="store_true",
        help="skip the polish without the neighbours' matrices (100 I; the comparison)",
    )
    ap.add_argument(
        "--query-only",
        action="store_true",
        help="only the query pass (new-task and best-of-3 query times per mode; seconds): for a quiet moment",
    )
    args = ap.parse_args()
    librarypolish.HESSIAN_NEIGHBOURS = args.hessian_neighbours
    load_before = os.getloadavg()
    tmp = Path(tempfile.mkdtemp(prefix="bench-library-"))
    libdir = Path(args.libdir) if args.libdir else tmp / "lib"
    spec = load_spec(_spec(tmp, args.modes))
    t0 = time.perf_counter()
    rep = build_library(spec, libdir, workers=args.workers)
    build_wall = time.perf_counter() - t0
    build = {**rep.to_dict(), "build_wall_s_with_cluster_start": build_wall}
    if rep.planned == 0 and (libdir / "build.json").is_file():  # nothing left to plan: the last build's figures
        build = {**json.loads((libdir / "build.json").read_text()), "from": "the last build of this library"}
    lib = MotionLibrary.load(libdir)
    t0 = time.perf_counter()
    fit = lib.fit()
    fit_s = time.perf_counter() - t0
    per_mode_build = _build_costs(lib)
    failed_plans = [
        {"params": e["params"], "mode": e["mode"], "message": e["message"]}
        for e in lib.entries.values()
        if not e["success"]
    ]
    queries = _held_out(args.queries, args.seed)
    if args.query_only:
        return _query_only(lib, queries, args)
    # warm-up: the first plan of a process loads the numba kernels
    warm = lib._load_task_script(lib._task(queries[0], args.modes[0]))[0]
    plan_cycle(lib.model, warm, args.modes[0])
    per_mode = {}
    for mode in args.modes:
        rows = []
        g = lib.fits[(mode, "loam")]
        refused = []
        load_q0 = os.getloadavg()
        qtimes, query_reference = _query_times(lib, queries, mode)
        load_q1 = os.getloadavg()
        for q in queries:
            try:  # a held-out task outside the hull of this mode's successful plans is refused, not generated
                lib.query(**q, mode=mode)
            except LibraryError as exc:
                refused.append({"params": q, "message": str(exc)})
                continue
            qt = qtimes[json.dumps(q, sort_keys=True)]
            gen = lib.query(**q, mode=mode)
            dense_cpus = []
            for _ in range(3):  # the re-check on the grid the nearest plans needed (dense=True)
                c = time.process_time()
                den = lib.query(**q, mode=mode, dense=True)
                dense_cpus.append(time.process_time() - c)
            t, c = time.perf_counter(), time.process_time()
            ret = lib.query(**q, mode=mode, retime=True) if mode != "min-torque" else gen
            retime_s, retime_cpu = time.perf_counter() - t, time.process_time() - c
            task = lib._task(q, mode)
            script = lib._load_task_script(task)[0]
            ends = [(s.start, s.end) for s in script.phases]
            p = np.array([getattr(task, a) for a in g.axes])
            t = time.perf_counter()
            for _ in range(100):
                g.predict(p, ends)
            gen_only = (time.perf_counter() - t) / 100
            # polish, the same polish without the neighbours' matrices, and the cold plan, in --repeat rounds
            # (interleaved: a few seconds in which this VM runs slow touch all three alike); each one's best
            # round counts, and every round must give the same result (the planner is deterministic)
            walls, cpus = ({k: [] for k in ("polish", "ident", "cold")} for _ in range(2))
            outs = {}
            for _ in range(args.repeat):
                polish = functools.partial(lib.query, **q, mode=mode, polish=True)
                runs = {"polish": polish}
                if not args.no_identity:
                    runs["ident"] = functools.partial(_without_matrices, polish)
                runs["cold"] = functools.partial(plan_cycle, lib.model, script, mode)
                for name, run in runs.items():
                    t, c = time.perf_counter(), time.process_time()
                    out = run()
                    walls[name].append(time.perf_counter() - t)
                    cpus[name].append(time.process_time() - c)
                    if name in outs and out.duration != outs[name].duration:
                        raise RuntimeError(f"{name} of {q}: {out.duration} s, then {outs[name].duration} s")
                    outs[name] = out
            pol, ident, cold = outs["polish"], outs.get("ident"), outs["cold"]
            polish_s, polish_cpu = min(walls["polish"]), min(cpus["polish"])
            ident_cpu = min(cpus["ident"]) if ident is not None else None
            cold_s, cold_cpu = min(walls["cold"]), min(cpus["cold"])
            worst = max(v for ph in gen.phases for v in ph.constraint_ratios.values())
            rows.append(
                {
                    "params": q,
                    "query_s": qt["best_s"],
                    "query_cpu_s": qt["best_cpu_s"],
                    "query_first_s": qt["first_s"],
                    "query_first_cpu_s": qt["first_cpu_s"],
                    "query_new_s": qt["new_s"],
                    "query_new_cpu_s": qt["new_cpu_s"],
                    "generator_s": gen_only,
                    "generated_success": gen.success,
                    "generated_max_ratio": worst,
                    "generated_failure": gen.failure or None,
                    "generated_duration_s": gen.duration,
                    "query_dense_cpu_s": min(dense_cpus),
                    "dense_success": den.success,
                    "dense_samples": [len(ph.t) for ph in den.phases],
                    "retime_s": retime_s,
                    "retime_cpu_s": retime_cpu,
                    "retimed_success": ret.success,
                    "retimed_duration_s": ret.duration,
                    "polish_s": polish_s,
                    "polish_cpu_s": polish_cpu,
                    "polish_success": pol.success,
                    "polished_duration_s": pol.duration,
                    # the squared-torque objective summed over the phases (what min-torque minimises)
                    "polished_objective": sum(ph.objective for ph in pol.phases),
                    "cold_objective": sum(ph.objective for ph in cold.phases),
                    "polish_failure": pol.failure or None,
                    "cold_s": cold_s,
                    "cold_cpu_s": cold_cpu,
                    "polish_cpu_rounds_s": cpus["polish"],
                    "cold_cpu_rounds_s": cpus["cold"],
                    "cold_success": cold.success,
                    "cold_duration_s": cold.duration,
                    "cold_failure": cold.failure or None,
                    # what the solves go to: SLSQP iterations and durations judged (min-time's line search)
                    "polish_iterations": [ph.iterations for ph in pol.phases],
                    "cold_iterations": [ph.iterations for ph in cold.phases],
                    "polish_durations_judged": [len(ph.evaluations) for ph in pol.phases],
                    # what each phase's polish solved (librarypolish): the result's mode, cold fallbacks, searches
                    "polish_mode": pol.mode,
                    "polish_solved": [s["solved"] for s in pol.provenance["library"].get("solved") or []],
                    "cold_durations_judged": [len(ph.evaluations) for ph in cold.phases],
                    # the same polish without the neighbours' matrices: 100 I (None with --no-identity)
                    "identity_polish_cpu_s": ident_cpu if ident is not None else None,
                    "identity_polish_success": ident.success if ident is not None else None,
                    "identity_polished_duration_s": ident.duration if ident is not None else None,
                    "identity_polish_iterations": [ph.iterations for ph in ident.phases] if ident is not None else None,
                }
            )
            print(
                f"{mode} {q}: query {qt['new_cpu_s'] * 1e3:.1f} ms CPU (a new task), "
                f"generated ok {gen.success} (max ratio {worst:.4f}), "
                f"polish {polish_s:.2f} s ({polish_cpu:.2f} CPU, it {sum(ph.iterations for ph in pol.phases)}) "
                f"{pol.success} {pol.duration:.3f} s, "
                + (
                    f"identity {ident_cpu:.2f} CPU it {sum(ph.iterations for ph in ident.phases)}, "
                    if ident is not None
                    else ""
                )
                + f"cold {cold_s:.2f} s {cold.success} "
                f"{cold.duration:.3f} s",
                file=sys.stderr,
                flush=True,
            )
        both = [r for r in rows if r["polish_success"] and r["cold_success"]]
        gaps = [r["polished_duration_s"] / r["cold_duration_s"] - 1 for r in both]
        obj_gaps = [r["polished_objective"] / r["cold_objective"] - 1 for r in both]
        gen_gaps = [r["generated_duration_s"] / r["cold_duration_s"] - 1 for r in rows if r["cold_success"]]
        ret_gaps = [
            r["retimed_duration_s"] / r["cold_duration_s"] - 1
            for r in rows
            if r["cold_success"] and r["retimed_success"]
        ]
        speed = [r["cold_cpu_s"] / r["polish_cpu_s"] for r in rows]
        idr = [r for r in rows if r["identity_polish_cpu_s"] is not None]
        ident_stats = (
            {
                "identity_polish_cpu_s_median": statistics.median(r["identity_polish_cpu_s"] for r in idr),
                "identity_speedup_median": statistics.median(r["cold_cpu_s"] / r["identity_polish_cpu_s"] for r in idr),
                "identity_polish_iterations_median": statistics.median(
                    sum(r["identity_polish_iterations"]) for r in idr
                ),
                "identity_polish_success": sum(bool(r["identity_polish_success"]) for r in idr),
                "matrix_vs_identity_cpu_median": statistics.median(
                    r["identity_polish_cpu_s"] / r["polish_cpu_s"] for r in idr
                ),
            }
            if idr
            else {}
        )
        per_mode[mode] = {
            "queries": len(rows),
            "refused_outside_hull": len(refused),
            "refused": refused,
            "query_ms_median": 1e3 * statistics.median(r["query_s"] for r in rows),
            "query_ms_p95": 1e3 * _pct([r["query_s"] for r in rows], 95),
            "query_cpu_ms_median": 1e3 * statistics.median(r["query_cpu_s"] for r in rows),
            "query_cpu_ms_p95": 1e3 * _pct([r["query_cpu_s"] for r in rows], 95),
            "query_cpu_ms_max": 1e3 * max(r["query_cpu_s"] for r in rows),
            # a new task (after _fresh): its best of 3 passes and its first call alone, in the query passes of their own
            "query_new_ms_median": 1e3 * statistics.median(r["query_new_s"] for r in rows),
            "query_new_ms_p95": 1e3 * _pct([r["query_new_s"] for r in rows], 95),
            "query_new_cpu_ms_median": 1e3 * statistics.median(r["query_new_cpu_s"] for r in rows),
            "query_new_cpu_ms_p95": 1e3 * _pct([r["query_new_cpu_s"] for r in rows], 95),
            "query_new_cpu_ms_max": 1e3 * max(r["query_new_cpu_s"] for r in rows),
            "query_first_ms_median": 1e3 * statistics.median(r["query_first_s"] for r in rows),
            "query_first_ms_p95": 1e3 * _pct([r["query_first_s"] for r in rows], 95),
            "query_first_cpu_ms_median": 1e3 * statistics.median(r["query_first_cpu_s"] for r in rows),
            "query_first_cpu_ms_p95": 1e3 * _pct([r["query_first_cpu_s"] for r in rows], 95),
            "query_first_cpu_ms_max": 1e3 * max(r["query_first_cpu_s"] for r in rows),
            "query_load_average": [load_q0, load_q1],
            "query_reference_ms": query_reference,
            "query_dense_cpu_ms_median": 1e3 * statistics.median(r["query_dense_cpu_s"] for r in rows),
            "dense_feasible_fraction": sum(r["dense_success"] for r in rows) / len(rows),
            "generator_ms_median": 1e3 * statistics.median(r["generator_s"] for r in rows),
            "generated_feasible_fraction": sum(r["generated_success"] for r in rows) / len(rows),
            "generated_max_ratio_median": statistics.median(r["generated_max_ratio"] for r in rows),
            "generated_duration_gap_median": statistics.median(gen_gaps) if gen_gaps else None,
            "retime_ms_median": 1e3 * statistics.median(r["retime_s"] for r in rows),
            "retime_cpu_ms_median": 1e3 * statistics.median(r["retime_cpu_s"] for r in rows),
            "retimed_feasible_fraction": sum(r["retimed_success"] for r in rows) / len(rows),
            "retimed_duration_gap_median": statistics.median(ret_gaps) if ret_gaps else None,
            "retimed_duration_gap_max": max(ret_gaps) if ret_gaps else None,
            "polish_s_median": statistics.median(r["polish_s"] for r in rows),
            "cold_s_median": statistics.median(r["cold_s"] for r in rows),
            "polish_cpu_s_median": statistics.median(r["polish_cpu_s"] for r in rows),
            "cold_cpu_s_median": statistics.median(r["cold_cpu_s"] for r in rows),
            "speedup_median": statistics.median(speed),
            "speedup_min": min(speed),
            "polish_success": sum(r["polish_success"] for r in rows),
            "cold_success": sum(r["cold_success"] for r in rows),
            "polish_fails_where_cold_succeeds": sum(r["cold_success"] and not r["polish_success"] for r in rows),
            "duration_gap_median": statistics.median(gaps) if gaps else None,
            "duration_gap_max_abs": max(abs(x) for x in gaps) if gaps else None,
            "objective_gap_median": statistics.median(obj_gaps) if obj_gaps else None,
            "objective_gap_max": max(obj_gaps) if obj_gaps else None,
            "objective_gap_min": min(obj_gaps) if obj_gaps else None,
            "polish_iterations_median": statistics.median(sum(r["polish_iterations"]) for r in rows),
            "polish_modes": dict(sorted(Counter(r["polish_mode"] for r in rows).items())),
            "polish_phases_planned_cold": sum(" cold" in x for r in rows for x in r["polish_solved"]),
            "polish_phases_line_search": sum(x.startswith("min-time: line") for r in rows for x in r["polish_solved"]),
            "cold_iterations_median": statistics.median(sum(r["cold_iterations"]) for r in rows),
            **ident_stats,
            "dig_depth_effect": _depth_effect(lib, mode),
            "rows": rows,
        }
    table = [
        "| mode | plans (failed) | held-out tasks queried (refused: outside the hull) "
        "| query CPU, a new task (best of 3 passes): median / p95 / max (first call alone: p95; caches filled: median; "
        "wall: median / p95) "
        "| generator alone | feasible as generated | "
        "generated vs cold duration | retimed: feasible, vs cold duration median (max), CPU "
        "| polish / cold CPU median | speed-up (CPU) median (min) | polish ok where cold ok "
        "| duration gap polished vs cold: median (max abs) | polished as (phases planned cold, line searches) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for mode, m in per_mode.items():
        n_plans = sum(1 for e in lib.entries.values() if e["mode"] == mode)
        n_failed = sum(1 for e in lib.entries.values() if e["mode"] == mode and not e["success"])
        ok_cold = m["cold_success"]
        table.append(
            f"| {mode} | {n_plans} ({n_failed}) | {m['queries']} ({m['refused_outside_hull']}) "
            f"| {m['query_new_cpu_ms_median']:.1f} / {m['query_new_cpu_ms_p95']:.1f} / "
            f"{m['query_new_cpu_ms_max']:.1f} ms ({m['query_first_cpu_ms_p95']:.1f}; {m['query_cpu_ms_median']:.1f}; "
            f"{m['query_new_ms_median']:.1f} / {m['query_new_ms_p95']:.1f} ms) | "
            f"{m['generator_ms_median']:.2f} ms | {m['generated_feasible_fraction'] * 100:.0f} % "
            f"(max ratio median {m['generated_max_ratio_median']:.4f}) | "
            f"{m['generated_duration_gap_median'] * 100:+.2f} % | {m['retimed_feasible_fraction'] * 100:.0f} %, "
            f"{m['retimed_duration_gap_median'] * 100:+.2f} % ({m['retimed_duration_gap_max'] * 100:+.2f} %), "
            f"{m['retime_cpu_ms_median']:.1f} ms | {m['polish_cpu_s_median']:.2f} / "
            f"{m['cold_cpu_s_median']:.2f} s | {m['speedup_median']:.1f}x ({m['speedup_min']:.1f}x) | "
            f"{ok_cold - m['polish_fails_where_cold_succeeds']} of {ok_cold} | "
            f"{m['duration_gap_median'] * 100:+.3f} % ({m['duration_gap_max_abs'] * 100:.3f} %) | "
            f"{', '.join(f'{k} {v}' for k, v in m['polish_modes'].items())} ({m['polish_phases_planned_cold']}, "
            f"{m['polish_phases_line_search']}) |"
        )
    result = {
        "command": "python benchmarks/bench_library.py " + " ".join(sys.argv[1:]),
        "code": os.environ.get("BENCH_CODE", "the working tree"),
        "grid": GRID,
        "modes": args.modes,
        "hessian_neighbours": args.hessian_neighbours,
        "repeat": args.repeat,
        "build": {**build, "fit_s": fit_s, "per_mode": per_mode_build},
        "fit": fit,
        "failed_plans": failed_plans,
        "per_mode": per_mode,
        "table": "\n".join(table),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
    }
    write_result(result, args.out)
    print("\n".join(table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
