"""The hydraulic reserve found automatically: the fastest plan whose forward simulation tracks.

A plan at the full limits (``[constraints] reserve = 1``) rides the pump-torque limit and the swing relief, and the
dynamic circuit of :mod:`excavator_pin.simulate` cannot follow it. ``reserve = r`` (:class:`~excavator_pin.
constraints.Limits`) holds the circuit's pressure and pump-torque rows at ``r`` of their limits.
:func:`search_reserve` plans at reserve 1, simulates the plan (:func:`~excavator_pin.simulate.simulate_cycle`,
used as a black box), and when it does not track, bisects the reserve on ``[r_min, 1]`` down to ``tolerance``
for the largest reserve whose plan tracks, i.e. the fastest cycle the circuit can follow.

Strategies (``ReserveSearchOptions.strategy``):

* ``"uniform"``: one reserve for every phase, each attempt planned and simulated as a whole cycle.
* ``"per-phase"`` (default): each phase gets its own reserve. The phases of a cycle chain at rest at the
  script's poses and the payload is the dig's swept volume capped at the bucket's capacity (which the dig must
  sweep), so a phase's plan depends on its own reserve only. Each phase that fails alone (simulated by itself
  from the plan's state, ``SimulationOptions.phases``) is bisected alone; the combined plan is then simulated
  as a whole cycle, which alone decides. When that fails (errors carried over a phase boundary), the reserves
  of the phases the whole run blames (errors over the tolerance, a relief opening) are capped by a common
  ``s`` bisected on whole-cycle runs, one step below the top tried first; if no ``s`` tracks, every phase's
  reserve is capped the same way.

Bisection assumes that tracking does not get worse with a smaller reserve; it is not proven. A plan that fails
to plan (an SLSQP failure) is retried once, warm-started from the nearest planned attempt with smaller
reserves (whose plan is feasible at the larger reserve too); if it still fails, the reserve counts as not
usable, which is recorded as a failed plan and not as proof that no plan exists there. Every attempt
(reserves, cycle duration, planned?, tracked?, tracking errors, reason, CPU time) is in the
:class:`ReserveSearch` record. With a ``workdir`` each plan (a normal result folder) and each simulation
summary is written there as soon as it is done, and a rerun with the same inputs reuses them.

Only the circuit hydraulics have the reserve (the Table-1 rows ignore it), so a Table-1 search is refused.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .circuitspec import circuit_spec
from .cycle import CycleResult, plan_cycle
from .errors import ExcavatorPinError
from .model import ExcavatorModel
from .outputs import write_json
from .provenance import model_fingerprint, package_version
from .reserverecord import RECORD, Attempt, ReserveSearch, _load_json, _short, _show
from .script import PHASE_ORDER, MotionScript, load_script
from .simulate import SimulationOptions, simulate_cycle

__all__ = [
    "RECORD",
    "Attempt",
    "ReserveSearch",
    "ReserveSearchOptions",
    "check_inputs",
    "check_reserve",
    "search_reserve",
    "with_reserve",
]

log = logging.getLogger(__name__)

STRATEGIES = ("per-phase", "uniform")
_DIGITS = 4  # reserves are rounded to 1e-4 (their tags and keys)


def check_reserve(value: float, where: str = "reserve") -> float:
    """``value`` as a reserve fraction (0.5 .. 1), or an :class:`ExcavatorPinError` naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0.5 <= value <= 1.0):
        raise ExcavatorPinError(
            f"{where} = {value!r}: expected a fraction of the circuit's pressure and pump-torque limits from 0.5 "
            "to 1 (e.g. 0.9 leaves 10 % to the valve controller)"
        )
    return float(value)


def with_reserve(script: MotionScript, reserves: float | dict[str, float]) -> MotionScript:
    """The script with ``[constraints] reserve`` replaced: one fraction for every phase, or per phase name.

    A dict needs every phase; the script's global limits take the smallest of them.
    """
    if isinstance(reserves, dict):
        missing = [p.name for p in script.phases if p.name not in reserves]
        if missing:
            raise ExcavatorPinError(f"reserves: no reserve for the phases {missing}")
        per = {p.name: check_reserve(reserves[p.name], f"reserve of {p.name}") for p in script.phases}
    else:
        r = check_reserve(reserves)
        per = {p.name: r for p in script.phases}
    phases = tuple(replace(p, limits=replace(p.limits, reserve=per[p.name])) for p in script.phases)
    return replace(script, phases=phases, limits=replace(script.limits, reserve=min(per.values())))


@dataclass(frozen=True)
class ReserveSearchOptions:
    """Settings of the search.

    Attributes:
        r_min: the smallest reserve tried (0.5 .. 1).
        tolerance: the bisection stops when the bracket (tracked, failed) is this narrow (fraction, > 0).
        strategy: ``"per-phase"`` or ``"uniform"`` (see the module docstring).
        simulation: the simulator's settings (verdict tolerances, integrator; ``phases`` restricts what is
            simulated, e.g. for a cheap check); its work mode is replaced by the script's.
        warm_retry: retry a failed plan warm-started from the nearest planned attempt.
    """

    r_min: float = 0.5
    tolerance: float = 0.05
    strategy: str = "per-phase"
    simulation: SimulationOptions = field(default_factory=SimulationOptions)
    warm_retry: bool = True

    def __post_init__(self) -> None:
        check_reserve(self.r_min, "r_min")
        if not (isinstance(self.tolerance, (int, float)) and 0.0 < self.tolerance <= 0.5):
            raise ExcavatorPinError(
                f"tolerance = {self.tolerance!r}: expected a reserve step from 0 to 0.5 (e.g. 0.05)"
            )
        if self.strategy not in STRATEGIES:
            raise ExcavatorPinError(f"strategy = {self.strategy!r}: expected one of {STRATEGIES}")


def _tag(reserves: dict) -> str:
    vals = [reserves[p] for p in PHASE_ORDER if p in reserves]
    if len(set(vals)) == 1:
        return f"r{vals[0]:.4f}"
    return "_".join(f"{p}{reserves[p]:.4f}" for p in PHASE_ORDER if p in reserves)


def _hash(*parts) -> str:
    h = hashlib.sha256()
    with np.printoptions(threshold=sys.maxsize, floatmode="unique"):
        for p in parts:
            h.update(repr(p).encode() + b"\0")
    return h.hexdigest()


class _Bisection:
    """Bisection of one reserve on ``[r_min, hi]``; ``hi`` failed, ``lo`` the largest tracked (None = none yet).

    ``guess``: tried first (e.g. one step below ``hi`` where the answer is expected near the top).
    """

    def __init__(self, hi: float, r_min: float, tol: float, guess: float | None = None) -> None:
        self.lo: float | None = None
        self.hi, self.r_min, self.tol = hi, r_min, tol
        self.guess = round(guess, _DIGITS) if guess is not None and r_min < guess < hi else None

    def next(self) -> float | None:
        if self.guess is not None:
            guess, self.guess = self.guess, None
            return guess
        base = self.lo if self.lo is not None else self.r_min
        if self.hi - base <= self.tol + 1e-9:
            # nothing tracked yet: the bottom of the range is the last thing to try
            return self.r_min if self.lo is None and self.hi > self.r_min + 1e-9 else None
        return round(0.5 * (base + self.hi), _DIGITS)

    def update(self, r: float, ok: bool) -> None:
        if ok:
            self.lo = r if self.lo is None else max(self.lo, r)
        else:
            self.hi = min(self.hi, r)

    def bracket(self) -> dict:
        return {"tracked": self.lo, "failed": self.hi}


class _Runner:
    """Plans and simulations, each made once, written to the work folder at once and reused from it."""

    def __init__(self, model, script, mode, opt, objective, duration_cap, workdir, progress) -> None:
        self.model, self.script, self.mode, self.opt = model, script, mode, opt
        self.objective, self.duration_cap = objective, duration_cap
        self.sim_opt = replace(opt.simulation, mode=script.work_mode, phases=None)
        self.sim_phases = tuple(p for p in PHASE_ORDER if p in (opt.simulation.phases or PHASE_ORDER))
        self.workdir = Path(workdir) if workdir is not None else None
        if self.workdir is not None:
            self.workdir.mkdir(parents=True, exist_ok=True)
        self.progress = progress
        self.base = _hash(package_version(), model_fingerprint(model), mode, objective, duration_cap)
        self.plans: dict[str, tuple[CycleResult, dict]] = {}
        self.sims: dict[tuple, Attempt] = {}
        self.attempts: list[Attempt] = []
        self.n_plans = self.n_sims = 0

    def _say(self, text: str) -> None:
        log.info("reserve search: %s", text)
        if self.progress is not None:
            self.progress(text)

    def _warm_source(self, reserves: dict) -> tuple[str, CycleResult] | None:
        """The nearest successful plan, preferring one whose reserves are all smaller (feasible here too)."""
        best = None
        for tag, (res, _) in self.plans.items():
            if not res.success:
                continue
            other = res.hydraulics.get("reserves") or {}
            d = max(abs(other.get(p, 1.0) - reserves[p]) for p in PHASE_ORDER)
            below = all(other.get(p, 1.0) <= reserves[p] + 1e-12 for p in PHASE_ORDER)
            rank = (not below, d)
            if best is None or rank < best[0]:
                best = (rank, tag, res)
        return None if best is None else (best[1], best[2])

    def plan(self, reserves: dict) -> tuple[CycleResult, dict, str]:
        tag = _tag(reserves)
        if tag in self.plans:
            return (*self.plans[tag], tag)
        script = with_reserve(self.script, reserves)
        key = _hash(self.base, script)
        folder = self.workdir / f"plan-{tag}" if self.workdir is not None else None
        if folder is not None:
            meta = _load_json(folder / "plan.json")
            if meta is not None and meta.get("key") == key:
                try:
                    result = CycleResult.load(folder)
                except ExcavatorPinError:
                    result = None
                if result is not None:
                    meta = {**meta, "reused": True}
                    self.plans[tag] = (result, meta)
                    return result, meta, tag
        self._say(f"planning at reserve {_show(reserves)}")
        cpu = time.process_time()
        kw = {"objective": self.objective, "duration_cap": self.duration_cap}
        result = plan_cycle(self.model, script, self.mode, **kw)
        self.n_plans += 1
        meta = {"key": key, "warm_start": None, "reused": False}
        if not result.success and self.opt.warm_retry:
            src = self._warm_source(reserves)
            if src is not None:
                self._say(f"the plan at reserve {_show(reserves)} failed cold; retrying from plan-{src[0]}")
                warm = plan_cycle(self.model, script, self.mode, initial=src[1].phases, **kw)
                self.n_plans += 1
                meta["cold_failure"] = result.failure
                if warm.success:
                    result, meta["warm_start"] = warm, f"plan-{src[0]}"
        meta["cpu_s"] = time.process_time() - cpu
        vals = set(reserves.values())
        result.hydraulics = {
            **result.hydraulics,
            "reserve": next(iter(vals)) if len(vals) == 1 else dict(reserves),
            "reserves": dict(reserves),
        }
        if folder is not None:
            tmp = folder.with_name(f".{folder.name}.partial")
            shutil.rmtree(tmp, ignore_errors=True)
            result.save(tmp)
            write_json(tmp / "plan.json", meta)
            shutil.rmtree(folder, ignore_errors=True)
            os.replace(tmp, folder)
        self.plans[tag] = (result, meta)
        return result, meta, tag

    def simulate(self, reserves: dict, phases: tuple[str, ...], kind: str) -> Attempt:
        reserves = {p: round(float(reserves[p]), _DIGITS) for p in PHASE_ORDER}
        memo = (_tag(reserves), phases)
        if memo in self.sims:
            return self.sims[memo]
        result, meta, tag = self.plan(reserves)
        durations = {p.phase: float(p.tf) for p in result.phases}
        bad = [p for p in result.phases if p.phase in phases and not p.success]
        common = {
            "index": len(self.attempts),
            "kind": kind,
            "reserves": reserves,
            "phases": list(phases),
            "phase_durations": durations,
            "plan": f"plan-{tag}",
            "warm_start": meta.get("warm_start"),
            # a plan's CPU goes to the first attempt that uses it (so that the attempts' CPU adds up)
            "plan_cpu_s": 0.0 if meta.get("reused") or meta.get("counted") else float(meta.get("cpu_s", 0.0)),
        }
        # what an earlier run spent on a plan read back from its folder (on the first attempt that uses it)
        earlier = float(meta.get("cpu_s", 0.0)) if meta.get("reused") and not meta.get("counted") else 0.0
        meta["counted"] = True
        if bad:
            reason = "; ".join(f"{p.phase}: {_short(p.message, 200)}" for p in bad)
            a = Attempt(
                **common,
                planned=False,
                tracked=None,
                duration=None,
                reason=f"the planner failed at this reserve ({reason}); not a proof that no plan exists",
                tracking={},
                reused=bool(meta.get("reused")),
                earlier_cpu_s=earlier,
            )
        else:
            sim_opt = replace(self.sim_opt, phases=None if phases == PHASE_ORDER else phases)
            key = _hash(meta["key"], sim_opt)
            name = f"sim-{tag}-{'+'.join(phases)}.json"
            path = self.workdir / name if self.workdir is not None else None
            saved = _load_json(path) if path is not None else None
            reused = saved is not None and saved.get("key") == key and isinstance(saved.get("summary"), dict)
            if reused:
                d, cpu, wall = saved["summary"], 0.0, 0.0
                earlier += float(saved.get("cpu_s", 0.0))
            else:
                self._say(f"simulating {'+'.join(phases)} of the plan at reserve {_show(reserves)}")
                cpu = time.process_time()
                sim = simulate_cycle(self.model, result, sim_opt)
                cpu = time.process_time() - cpu
                self.n_sims += 1
                d = sim.to_dict()
                wall = float(d.get("wall_time_s", 0.0))
                if path is not None:
                    write_json(path, {"key": key, "summary": d, "cpu_s": cpu})
            a = Attempt(
                **common,
                planned=True,
                tracked=not d["failed"],
                duration=float(sum(durations.values())),
                reason="; ".join(d["reasons"]),
                tracking={k: v for k, v in d.items() if k != "wall_time_s"},
                sim_cpu_s=cpu,
                sim_wall_s=wall,
                reused=reused and bool(meta.get("reused")),
                simulation=name,
                earlier_cpu_s=earlier,
            )
        self.attempts.append(a)
        self.sims[memo] = a
        if self.workdir is not None:  # the attempts so far, for a look during a long run
            write_json(self.workdir / "reserve_search.partial.json", [asdict(x) for x in self.attempts])
        self._say(a.line())
        return a


def check_inputs(model: ExcavatorModel, script: MotionScript, mode: str) -> None:
    """Refuse a search that cannot work: Table-1 hydraulics (no reserve, no circuit to simulate), a bad mode."""
    kind = script.hydraulics if script.hydraulics is not None else circuit_spec(model).model
    if kind != "circuit":
        where = f"{script.path}: [hydraulics] model" if script.hydraulics is not None else f"{model.name}'s machine"
        raise ExcavatorPinError(
            f"reserve search: the hydraulics are {kind!r} ({where}); the reserve holds the circuit's pressure and "
            "pump-torque rows and the forward simulation runs through the circuit, so the search needs the "
            'circuit hydraulics (--hydraulics circuit, or [hydraulics] model = "circuit" in the script)'
        )
    if mode not in ("min-time", "min-time-direct", "min-torque"):
        raise ExcavatorPinError(f"reserve search: mode = {mode!r}: expected min-time, min-time-direct or min-torque")


def search_reserve(
    model: ExcavatorModel,
    script: MotionScript | str | Path | None = None,
    mode: str = "min-time-direct",
    options: ReserveSearchOptions | None = None,
    *,
    objective: str | None = None,
    duration_cap: float = 1.1,
    workdir: str | Path | None = None,
    progress=None,
) -> tuple[ReserveSearch, CycleResult | None]:
    """The largest hydraulic reserve whose plan the dynamic circuit tracks (see the module docstring).

    Args:
        model: the machine (circuit hydraulics).
        script: a :class:`~excavator_pin.script.MotionScript`, a path, or None for the model's default; its own
            ``reserve`` values are replaced by the search's.
        mode: the planning mode (:func:`~excavator_pin.cycle.plan_cycle`); objective, duration_cap: as there.
        options: the search's settings.
        workdir: a folder for each attempt's plan (a result folder ``plan-TAG``) and simulation summary
            (``sim-TAG-PHASES.json``), written as each is done; a rerun with the same inputs reuses them.
        progress: optional ``progress(text)`` called for each step (also logged at INFO).

    Returns:
        The record and the chosen plan (None when no tried reserve tracks: the record's verdict is FAILED).
    """
    opt = options or ReserveSearchOptions()
    if not isinstance(script, MotionScript):
        script = load_script(model, script)
    check_inputs(model, script, mode)
    cpu0, wall0, load0 = time.process_time(), time.perf_counter(), os.getloadavg()
    run = _Runner(model, script, mode, opt, objective, duration_cap, workdir, progress)
    ph = run.sim_phases
    record = ReserveSearch(
        mode=objective or mode,
        options={
            "r_min": opt.r_min,
            "tolerance": opt.tolerance,
            "strategy": opt.strategy,
            "warm_retry": opt.warm_retry,
            "simulated_phases": list(ph),
            "stroke_tolerance_mm": 1e3 * opt.simulation.tol_stroke,
            "swing_tolerance_deg": math.degrees(opt.simulation.tol_swing),
            "work_mode": script.work_mode,
            "rtol": opt.simulation.rtol,
            "objective": objective,
            "planning_mode": mode,
        },
        model=model_fingerprint(model),
        script=str(script.path) if script.path else "",
        version=package_version(),
    )
    ones = dict.fromkeys(PHASE_ORDER, 1.0)
    first = run.simulate(ones, ph, "cycle")
    if not first.tracked:
        if opt.strategy == "uniform" or len(ph) == 1:
            _uniform(run, opt, record)
        else:
            _per_phase(run, opt, record)
    tracked = [a for a in run.attempts if a.kind == "cycle" and a.tracked]
    chosen = min(tracked, key=lambda a: (a.duration, -min(a.reserves.values())), default=None)
    record.attempts = run.attempts
    record.chosen = chosen.index if chosen is not None else None
    record.plans, record.simulations = run.n_plans, run.n_sims
    record.cpu_s, record.wall_s = time.process_time() - cpu0, time.perf_counter() - wall0
    record.loadavg = [list(load0), list(os.getloadavg())]
    run._say(record.lines()[0].split(" ", 2)[2])  # the verdict, without "reserve search"
    return record, (run.plans[_tag(chosen.reserves)][0] if chosen is not None else None)


def _uniform(run: _Runner, opt: ReserveSearchOptions, record: ReserveSearch) -> None:
    b = _Bisection(1.0, opt.r_min, opt.tolerance)
    while (r := b.next()) is not None:
        a = run.simulate(dict.fromkeys(PHASE_ORDER, r), run.sim_phases, "cycle")
        b.update(r, bool(a.tracked))
    record.brackets["cycle"] = b.bracket()


def _per_phase(run: _Runner, opt: ReserveSearchOptions, record: ReserveSearch) -> None:
    ones = dict.fromkeys(PHASE_ORDER, 1.0)
    alone = {p: run.simulate(ones, (p,), "phase") for p in run.sim_phases}
    bis = {p: _Bisection(1.0, opt.r_min, opt.tolerance) for p, a in alone.items() if not a.tracked}
    while True:
        steps = {p: r for p, b in bis.items() if (r := b.next()) is not None}
        if not steps:
            break
        reserves = {p: steps.get(p, bis[p].lo if p in bis and bis[p].lo is not None else 1.0) for p in PHASE_ORDER}
        for p, r in steps.items():
            bis[p].update(r, bool(run.simulate(reserves, (p,), "phase").tracked))
    for p, b in bis.items():
        record.brackets[p] = b.bracket()
    if any(b.lo is None for b in bis.values()):
        return  # a phase tracks alone at no tried reserve: FAILED (the brackets say which)
    star = {p: bis[p].lo if p in bis else 1.0 for p in PHASE_ORDER}
    whole = run.simulate(star, run.sim_phases, "cycle")
    if whole.tracked:
        return
    # the phases track alone but not together (errors carried over a phase boundary): cap the reserves of the
    # phases the whole run blames by a common s, bisected on whole-cycle runs (one step below the top first:
    # each of them tracked alone there); if that finds nothing, cap all
    blamed = _blamed(whole, opt.simulation) or list(run.sim_phases)
    for group in (blamed, list(run.sim_phases)):
        top = max(star[p] for p in group)
        b = _Bisection(top, opt.r_min, opt.tolerance, guess=top - opt.tolerance)
        while (cap := b.next()) is not None:
            reserves = {p: min(star[p], cap) if p in group else star[p] for p in PHASE_ORDER}
            b.update(cap, bool(run.simulate(reserves, run.sim_phases, "cycle").tracked))
        record.brackets[f"cap {'+'.join(group)}"] = b.bracket()
        if b.lo is not None or group == list(run.sim_phases):
            return


def _blamed(a: Attempt, sim: SimulationOptions) -> list[str]:
    """The phases of a failed whole run whose errors pass the tolerances or in which a relief opened."""
    tol_mm, tol_deg = 1e3 * sim.tol_stroke, math.degrees(sim.tol_swing)
    out = {
        ph
        for ph, e in a.tracking.get("per_phase", {}).items()
        if max(e["stroke_max_mm"].values()) > tol_mm or e["swing_max_deg"] > tol_deg
    }
    ends = np.cumsum([a.phase_durations[p] for p in a.phases])
    for e in a.tracking.get("peak_pressure_MPa", {}).values():
        if e["peak"] is not None and e["peak"] > e["setting"] and e.get("at_s") is not None:  # None: not reached
            out.add(a.phases[min(int(np.searchsorted(ends, e["at_s"])), len(a.phases) - 1)])
    return [p for p in a.phases if p in out]
