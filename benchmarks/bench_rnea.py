"""Benchmark of the compiled value-only tree RNEA (excavator_pin.kernels.rnea) against Pinocchio's loop.

Measures, in one run on closed-loop states of the shipped 30 t machine (a swing-and-dig trajectory through
``inverse_dynamics_trajectory``, a payload filling the bucket), microseconds of CPU time per sample of

  (a) ``dynamics.engine._tree`` values by the compiled kernel (one call for all samples),
  (b) ``dynamics.engine._tree`` values by the Pinocchio loop (``pin.rnea`` per sample, ``compiled=False``),
  (c) the kernel alone (the packed arrays ready),
  (d) ``inverse_dynamics_trajectory(derivatives=False)`` with the kernel and with the Pinocchio loop,

at N = 31, 151 and 601, each timed in turn, block by block (interleaved, so that the shared machine's
speed changes hit both alike), the best and the median of the repeats, and the ratios (b)/(a) and
(d loop)/(d kernel) of the same run. With ``--library DIR`` it also times ``MotionLibrary.query`` of that
library (held-out tasks of bench_library.py, each after emptying the task caches, best of 3 calls) with
the kernel and with the Pinocchio loop in alternating rounds. Writes JSON to
``benchmarks/results/bench_rnea.json`` (or ``--out``).

Run: ``python benchmarks/bench_rnea.py [--repeat 9] [--library DIR] [--tasks 30] [--out FILE]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

import excavator_pin as ep
from excavator_pin.dynamics.engine import _Engine, _engine, _tree
from excavator_pin.model import load_model, shipped_model_path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_result


def states(model: ep.ExcavatorModel, n: int, T: float = 4.0) -> tuple:
    """Closed-loop tree states ``(Q, V, A)`` (n, nv) of a swing-and-dig trajectory, and the payload (n,) (kg)."""
    t = np.linspace(0.0, T, n)
    lo, hi = model.qa_lower, model.qa_upper
    mid, amp = 0.5 * (lo + hi), 0.35 * (hi - lo)
    mid[0], amp[0] = 0.0, 1.0
    w = 2 * np.pi / T
    qa = mid + np.sin(w * t)[:, None] * amp
    dqa = w * np.cos(w * t)[:, None] * amp
    ddqa = -(w**2) * np.sin(w * t)[:, None] * amp
    payload = np.linspace(0.0, 2000.0, n)
    traj = ep.inverse_dynamics_trajectory(model, qa, dqa, ddqa, payload=payload)
    X = (qa, dqa, ddqa, payload)
    return np.ascontiguousarray(traj.q), np.ascontiguousarray(traj.v), np.ascontiguousarray(traj.a), payload, X


def interleaved(fns: dict, repeat: int, block: float = 0.01) -> dict:
    """CPU seconds per call of each function, measured in turn, block by block (``repeat`` rounds, blocks
    of about ``block`` s): ``{name: (best, median)}``."""
    calls = {}
    for name, fn in fns.items():
        fn()
        c0 = time.process_time()
        fn()
        calls[name] = max(1, round(block / max(time.process_time() - c0, 1e-6)))
    cpu = {name: [] for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            c0 = time.process_time()
            for _ in range(calls[name]):
                fn()
            cpu[name].append((time.process_time() - c0) / calls[name])
    return {name: (float(np.min(t)), float(np.median(t))) for name, t in cpu.items()}


def tree_costs(model: ep.ExcavatorModel, sizes: tuple, repeat: int) -> dict:
    eng = _engine(model)
    kernel, packed = eng.rnea()
    out = {}
    for N in sizes:
        Q, V, A, mass, (qa, dqa, ddqa, payload) = states(model, N)
        TR = np.empty((N, eng.nv))

        def public_loop(qa=qa, dqa=dqa, ddqa=ddqa, payload=payload):
            saved, eng._rnea = eng._rnea, False  # "unsupported": the Pinocchio loop
            try:
                ep.inverse_dynamics_trajectory(model, qa, dqa, ddqa, payload=payload)
            finally:
                eng._rnea = saved

        fns = {
            "tree_kernel": lambda Q=Q, V=V, A=A, mass=mass, TR=TR: _tree(eng, Q, V, A, mass, False, TR),
            "tree_pinocchio": lambda Q=Q, V=V, A=A, mass=mass, TR=TR: _tree(
                eng, Q, V, A, mass, False, TR, compiled=False
            ),
            "kernel_only": lambda Q=Q, V=V, A=A, mass=mass, TR=TR: kernel(Q, V, A, mass, *packed, TR),
            "trajectory_kernel": lambda qa=qa, dqa=dqa, ddqa=ddqa, payload=payload: ep.inverse_dynamics_trajectory(
                model, qa, dqa, ddqa, payload=payload
            ),
            "trajectory_pinocchio": public_loop,
        }
        # the same numbers either way (to round-off), checked on the benchmark's own states
        got, ref = np.empty((N, eng.nv)), np.empty((N, eng.nv))
        _tree(eng, Q, V, A, mass, False, got)
        _tree(eng, Q, V, A, mass, False, ref, compiled=False)
        rel = float(np.max(np.abs(got - ref) / np.max(np.abs(ref), axis=1, keepdims=True)))
        t = interleaved(fns, repeat)
        us = {name: {"best": b / N * 1e6, "median": m / N * 1e6} for name, (b, m) in t.items()}
        out[str(N)] = {
            "us_per_sample": us,
            "ratio_tree_pinocchio_over_kernel": {
                k: us["tree_pinocchio"][k] / us["tree_kernel"][k] for k in ("best", "median")
            },
            "ratio_trajectory_pinocchio_over_kernel": {
                k: us["trajectory_pinocchio"][k] / us["trajectory_kernel"][k] for k in ("best", "median")
            },
            "saved_us_per_call_tree": (t["tree_pinocchio"][0] - t["tree_kernel"][0]) * 1e6,
            "max_relative_difference": rel,
        }
    return out


def query_costs(library: str, tasks: int, rounds: int, mode: str) -> dict:
    """MotionLibrary.query CPU ms per held-out task, kernel and Pinocchio loop in alternating rounds."""
    from bench_library import _fresh, _held_out

    from excavator_pin.library import MotionLibrary

    lib = MotionLibrary.load(library)
    lib.fit()
    queries = _held_out(tasks, 14)
    original = _Engine.rnea

    def loop(self):  # every engine "unsupported": the Pinocchio loop
        return None

    def one_round(use_kernel: bool) -> list:
        _Engine.rnea = original if use_kernel else loop
        try:
            ts = []
            for q in queries:
                best = np.inf
                for _ in range(3):
                    _fresh(lib)
                    c0 = time.process_time()
                    lib.query(**q, mode=mode)
                    best = min(best, time.process_time() - c0)
                ts.append(best * 1e3)
            return ts
        finally:
            _Engine.rnea = original

    for q in queries[:3]:  # warm-up (kernels loaded, clients built)
        lib.query(**q, mode=mode)
    per = {"kernel": [], "pinocchio": []}
    for r in range(rounds):
        for name in ("pinocchio", "kernel") if r % 2 == 0 else ("kernel", "pinocchio"):
            per[name].append(one_round(name == "kernel"))
    best = {name: np.min(np.array(v), axis=0) for name, v in per.items()}  # per task, best over rounds
    ratio = best["pinocchio"] / best["kernel"]
    return {
        "library": library,
        "mode": mode,
        "tasks": tasks,
        "rounds": rounds,
        "ms_per_task": {name: [round(float(x), 3) for x in v] for name, v in best.items()},
        "median_ms": {name: float(np.median(v)) for name, v in best.items()},
        "max_ms": {name: float(np.max(v)) for name, v in best.items()},
        "ratio_pinocchio_over_kernel": {"median": float(np.median(ratio)), "min": float(np.min(ratio))},
        "round_medians_ms": {name: [float(np.median(x)) for x in v] for name, v in per.items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--library", default=None, help="also time MotionLibrary.query of this library")
    ap.add_argument("--tasks", type=int, default=30)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--mode", default="min-time-direct")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "bench_rnea.json"))
    args = ap.parse_args()
    load_start = os.getloadavg()
    c0, t0 = time.process_time(), time.perf_counter()
    model = load_model(shipped_model_path("excavator_30t"))
    result = {
        "benchmark": "bench_rnea",
        "model": "excavator_30t",
        "what": "CPU us per sample of the tree's value-only inverse dynamics: dynamics.engine._tree by the "
        "compiled RNEA (kernels/rnea.py, one call) vs by the Pinocchio loop (pin.rnea per sample), the kernel "
        "alone, and inverse_dynamics_trajectory(derivatives=False) either way; interleaved blocks, best and "
        "median of the repeats",
        "repeat": args.repeat,
        "sizes": tree_costs(model, (31, 151, 601), args.repeat),
    }
    if args.library:
        result["query"] = query_costs(args.library, args.tasks, args.rounds, args.mode)
    share = (time.process_time() - c0) / max(time.perf_counter() - t0, 1e-9)
    write_result(result, args.out, load_start, share)


if __name__ == "__main__":
    main()
