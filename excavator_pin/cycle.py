"""The truck-loading cycle: plan the four phases of a motion script, and the result with save/load.

Phases chain: each phase starts where the previous one ends; the swept volume
of the planned dig (capped at the bucket capacity) times the soil density is
the lift payload; during dump it falls linearly with the bucket angle between
the dump's start and end angles. Scripts are read by :mod:`excavator_pin.script`.

Units: SI (m, rad, s, m^3, kg, N, Pa, W).
"""

from __future__ import annotations

import csv
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .constraints import ExcavatorPhaseClient, Limits
from .cycleholds import failed_at_once, least_payload, unheld_dig_end
from .energy import cycle_energy
from .energyobjective import solve_min_energy, solve_min_energy_capped
from .errors import ExcavatorPinError
from .model import ExcavatorModel
from .outputs import atomic_path, write_json
from .planner import PhaseResult, solve_min_time, solve_min_time_direct, solve_min_torque
from .provenance import provenance
from .screening import blas_threads
from .script import PHASE_ORDER, MotionScript, PhaseSpec, ScriptError, default_script_path, load_script
from .soil import SoilModel
from .spline import BoundaryConditions
from .truck import Truck

__all__ = [
    "CycleResult",
    "MotionScript",
    "PhaseSpec",
    "ScriptError",
    "default_script_path",
    "load_script",
    "phase_flags",
    "plan_cycle",
]

MODES = ("min-time", "min-torque", "min-time-direct")
#: objectives beside each mode's own (``plan --objective``); a result's mode is then the objective's name
OBJECTIVES = ("min-energy",)


#: trajectory.csv columns: (name, unit) per actuator, swing first
_CSV_NAMES = ("swing", "boom", "arm", "bucket")


def _csv_columns(names: tuple[str, ...] = _CSV_NAMES, pumps: int = 0) -> list[str]:
    """The trajectory.csv header: every column name ends in its SI unit (``pumps``: the circuit's pump
    pressure and flow columns)."""
    rot = {names[0]}

    def unit(n, rot_unit, lin_unit):
        return rot_unit if n in rot else lin_unit

    return (
        ["t_s", "phase"]
        + [f"qa_{n}_{unit(n, 'rad', 'm')}" for n in names]
        + [f"qa_dot_{n}_{unit(n, 'rad_s', 'm_s')}" for n in names]
        + [f"tau_{n}_{unit(n, 'Nm', 'N')}" for n in names]
        + [f"p_head_{n}_Pa" for n in names[1:]]
        + [f"p_rod_{n}_Pa" for n in names[1:]]
        + [f"flow_{n}_m3_s" for n in names]
        + ["power_total_W"]
        + [f"pump_pressure_{j + 1}_Pa" for j in range(pumps)]
        + [f"pump_flow_{j + 1}_m3_s" for j in range(pumps)]
    )


#: what trajectory.csv's pressure, flow and power columns are, per hydraulic model
_CSV_HYDRAULICS = {
    "table1": "hydraulics table1 (p_head/p_rod: the force over one side's area, the other side at 0 Pa; "
    "flow: A v; power_total: sum max(tau v, 0))",
    "circuit": "hydraulics circuit, work mode {mode} (p_head/p_rod: chamber pressures with back-pressure and "
    "friction; flow: each actuator's pump flow; power_total: the pumps' sum p_j Q_j; pump_pressure / pump_flow "
    "per pump)",
}


def phase_flags(p: PhaseResult) -> list[str]:
    """The honesty flags of a phase result, short (for summaries): "FAILED", then ``p.flags``.

    ``p.flags`` (:data:`~excavator_pin.recheck.FLAGS`: "not proven minimal",
    "not a minimum time") are set by the solvers where they find the condition.
    """
    return (["FAILED"] if not p.success else []) + list(getattr(p, "flags", ()) or ())


@dataclass
class CycleResult:
    """A planned truck-loading cycle.

    Attributes:
        mode: "min-time", "min-time-direct" or "min-torque".
        phases: the four :class:`~excavator_pin.planner.PhaseResult`.
        script: path of the motion script.
        truck: the script's truck table; terrain: its terrain description.
        provenance: where the result came from (model folder and hash, script
            and its hash, package version, mode; see :mod:`excavator_pin.provenance`).
        warnings: warnings about the input (implausible but accepted values).
        energy: the cycle's energy and fuel through the circuit model, power mode
            (:meth:`excavator_pin.energy.EnergyReport.to_dict`: J, kg, L, m^3); {} = not computed.
        hydraulics: how it was planned: ``model`` ("circuit" or "table1"), ``work_mode`` (the
            circuit's) and ``dig_fill`` (the bucket filled during the dig); {} = not recorded.
        success: every phase succeeded.
    """

    mode: str
    phases: list[PhaseResult]
    script: str = ""
    truck: dict = field(default_factory=dict)
    terrain: list | dict = field(default_factory=list)
    provenance: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    energy: dict = field(default_factory=dict)
    hydraulics: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return all(p.success for p in self.phases)

    @property
    def duration(self) -> float:
        """Total duration (s)."""
        return float(sum(p.tf for p in self.phases))

    @property
    def objective(self) -> float:
        """Integral of ||tau / tau_max||^2 over the cycle (s)."""
        return float(sum(p.objective for p in self.phases))

    @property
    def avg_sq_torque(self) -> float:
        """Cycle average of ||tau / tau_max||^2 (paper Table 5)."""
        return self.objective / self.duration

    @property
    def failure(self) -> str:
        """One line naming the failed phases and why ("" when every phase succeeded)."""
        bad = [p for p in self.phases if not p.success]
        if not bad:
            return ""
        return "; ".join(f"{p.phase}: {p.message}" for p in bad)

    def minimised(self) -> dict:
        """What the planner minimised: ``quantity``, ``value`` (None where not recorded) and ``unit`` (SI).

        ``objective_s`` of :meth:`summary` is always the squared-torque integral; for a min-energy plan that is
        a figure for comparison, and the minimised engine energy is the energy report's ``engine`` (J). A motion
        generated by the motion library (``provenance["library"]["generated"]``) was not optimised: nothing was
        minimised for it (``value`` None), only for the library's plans it was generated from.
        """
        if ((self.provenance or {}).get("library") or {}).get("generated"):
            what = "the cycle duration" if self.mode.startswith("min-time") else "the squared torque"
            return {
                "quantity": f"nothing: generated by the motion library from plans that minimised {what}",
                "value": None,
                "unit": None,
            }
        if self.mode.startswith("min-time"):
            return {"quantity": "cycle duration", "value": self.duration, "unit": "s"}
        if self.mode == "min-energy":
            return {
                "quantity": "engine energy through the circuit model (the energy report's engine energy)",
                "value": self.energy.get("engine") if self.energy else None,
                "unit": "J",
            }
        return {"quantity": "integral over the cycle of ||tau / tau_max||^2", "value": self.objective, "unit": "s"}

    def summary(self) -> dict:
        return {
            "mode": self.mode,
            "script": self.script,
            "success": self.success,
            "failure": self.failure or None,
            "duration_s": self.duration,
            "objective_s": self.objective,
            "avg_sq_torque": self.avg_sq_torque,
            "minimised": self.minimised(),
            "solve_time_s": float(sum(p.solve_time for p in self.phases)),
            "warnings": list(self.warnings),
            "provenance": self.provenance,
            "truck": self.truck,
            "terrain": self.terrain,
            "phases": [{**p.summary(), "flags": phase_flags(p)} for p in self.phases],
            "energy": self.energy or None,
            "hydraulics": self.hydraulics or None,
        }

    def save(self, folder: str | Path) -> None:
        """Write ``result.json``, ``trajectory.csv`` and ``result.npz`` into ``folder``.

        Each file is written atomically (a temporary name, then renamed). The
        JSON is strict (non-finite numbers as ``null``). A failed result says so
        in the first line of the CSV (``# FAILED: ...``) and in ``success`` /
        ``failure`` of the JSON.
        """
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        write_json(folder / "result.json", self.summary())
        arrays = {}
        for i, p in enumerate(self.phases):
            arrays.update(p.arrays(prefix=f"p{i}_"))
        with atomic_path(folder / "result.npz") as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **arrays)
        with atomic_path(folder / "trajectory.csv") as tmp, open(tmp, "w", newline="") as fh:
            if not self.success:
                fh.write(f"# FAILED: this is not a valid plan; {' '.join(self.failure.split())}\n")
            kinds = sorted({p.hydraulics or "table1" for p in self.phases})
            modes = sorted({p.work_mode for p in self.phases if p.work_mode})
            what = "; ".join(_CSV_HYDRAULICS.get(k, k).format(mode="/".join(modes)) for k in kinds)
            fh.write(
                "# excavator-pin planned cycle; SI units, named at the end of each column: s, rad, m, rad_s = rad/s, "
                f"m_s = m/s, Nm = N m, N, Pa, m3_s = m3/s, W; {what}\n"
            )
            pumps = max((np.shape(p.pump_pressure)[1] for p in self.phases if np.ndim(p.pump_pressure) == 2), default=0)
            w = csv.writer(fh)
            w.writerow(_csv_columns(pumps=pumps))
            t0 = 0.0
            for p in self.phases:
                for k in range(len(p.t)):
                    if k == 0 and t0 > 0:
                        continue  # shared sample with the previous phase's end
                    row = [f"{t0 + p.t[k]:.5f}", p.phase]
                    row += [f"{x:.7g}" for x in (*p.qa[k], *p.qa_dot[k], *p.tau_a[k])]
                    row += [f"{x:.7g}" for x in (*p.p_head[k], *p.p_rod[k], *p.flow[k], p.power_total[k])]
                    if pumps:
                        pp, pq = np.asarray(p.pump_pressure), np.asarray(p.pump_flow)
                        have = pp.ndim == 2 and pp.shape[1] == pumps
                        row += [f"{x:.7g}" for x in (*pp[k], *pq[k])] if have else [""] * (2 * pumps)
                    w.writerow(row)
                t0 += p.tf

    @classmethod
    def load(cls, folder: str | Path) -> CycleResult:
        """Read a result written by :meth:`save`."""
        folder = Path(folder)
        if folder.is_file():
            raise ExcavatorPinError(f"{folder}: is a file; give the result folder ({folder.parent})")
        if not folder.is_dir():
            raise ExcavatorPinError(f"{folder}: no such result folder")
        for name in ("result.json", "result.npz"):
            if not (folder / name).is_file():
                raise ExcavatorPinError(f"{folder}: no {name} (not a result folder written by excavator-pin plan)")
        try:
            summary = json.loads((folder / "result.json").read_text())
        except (ValueError, OSError) as exc:
            raise ExcavatorPinError(f"{folder / 'result.json'}: not readable JSON: {exc}") from None
        if not isinstance(summary, dict) or summary.get("mode") not in (*MODES, *OBJECTIVES):
            raise ExcavatorPinError(
                f"{folder / 'result.json'}: not a planned cycle of excavator-pin plan (no 'mode' out of {MODES})"
            )
        names = [s.get("phase") if isinstance(s, dict) else None for s in summary.get("phases") or []]
        if names != list(PHASE_ORDER):
            raise ExcavatorPinError(
                f"{folder / 'result.json'}: field 'phases': expected the phases {list(PHASE_ORDER)} in order, "
                f"got {names}; the file was edited or comes from elsewhere: re-plan"
            )
        try:
            with np.load(folder / "result.npz") as data:
                arrays = {k: data[k] for k in data.files}
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
            raise ExcavatorPinError(
                f"{folder / 'result.npz'}: not readable (truncated or not a result): {exc}"
            ) from None
        try:
            phases = [PhaseResult.from_parts(s, arrays, prefix=f"p{i}_") for i, s in enumerate(summary["phases"])]
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            raise ExcavatorPinError(
                f"{folder}: result.json and result.npz do not fit together (missing or bad entry {exc}); re-plan"
            ) from None
        for p in phases:
            arrs = (p.t, p.qa, p.qa_dot, p.tau_a)
            if any(a is None or np.ndim(a) == 0 for a in arrs) or len(p.t) < 2 or len({len(a) for a in arrs}) > 1:
                raise ExcavatorPinError(
                    f"{folder / 'result.npz'}: phase {p.phase!r}: arrays of unequal length; re-plan"
                )
        return cls(
            summary["mode"],
            phases,
            summary.get("script", ""),
            summary.get("truck", {}),
            summary.get("terrain", []),
            summary.get("provenance", {}) or {},
            summary.get("warnings", []) or [],
            summary.get("energy") or {},
            summary.get("hydraulics") or {},
        )


def phase_client(
    model: ExcavatorModel,
    name: str,
    script: MotionScript,
    q_start: np.ndarray,
    q_end: np.ndarray,
    *,
    payload: float = 0.0,
    soil_model: SoilModel | None = None,
    limits: Limits | None = None,
    hydraulics: str | None = None,
) -> ExcavatorPhaseClient:
    """The planning client of one phase with the script's terrain, soil and limits.

    ``payload`` (kg) applies to lift and dump; for dump it falls between the
    bucket angles of ``q_start`` and ``q_end``. ``limits`` default to the
    script's global [constraints]. ``hydraulics``: "table1" or "circuit"; None = the script's
    ``[hydraulics] model``, else the model's. The circuit's work mode and the dig's fill are the
    script's (``[hydraulics] work_mode``, ``[dig] fill``).
    """
    from .kinematics import bucket_pose

    dump_angles = None
    if name == "dump":
        dump_angles = (bucket_pose(model, q_start).angle, bucket_pose(model, q_end).angle)
    if name == "dig" and soil_model is None:
        soil_model = SoilModel.for_bucket(script.soil, script.terrain, model.bucket)
    return ExcavatorPhaseClient(
        model,
        name,
        terrain=script.terrain,
        soil=soil_model if name == "dig" else None,
        payload=payload if name in ("lift", "dump") else 0.0,
        dump_angles=dump_angles,
        limits=limits if limits is not None else script.limits,
        truck=Truck.from_dict(script.truck) if script.truck else None,
        hydraulics=hydraulics if hydraulics is not None else getattr(script, "hydraulics", None),
        work_mode=getattr(script, "work_mode", "power"),
        dig_fill=getattr(script, "dig_fill", True),
    )


def _warm_start(phase, options, name: str) -> tuple[np.ndarray, float]:
    """Free control points (flattened) and tf of a warm start for one phase (see :func:`plan_cycle`)."""
    C = np.asarray(phase.control_points, dtype=float)
    tf = float(phase.tf)
    if C.ndim != 2 or C.shape[0] != options.control_points or not np.all(np.isfinite(C)):
        raise ExcavatorPinError(
            f"initial: phase {name!r}: expected ({options.control_points}, na) finite control points "
            f"([options] control_points of the script), got shape {C.shape}"
        )
    if not (np.isfinite(tf) and tf > 0):
        raise ExcavatorPinError(f"initial: phase {name!r}: tf must be a positive duration in s, got {tf!r}")
    return C[3:-3].reshape(-1), tf


def plan_cycle(
    model: ExcavatorModel,
    script: MotionScript | str | Path | None = None,
    mode: str = "min-time",
    *,
    progress=None,
    initial=None,
    objective: str | None = None,
    duration_cap: float = 1.1,
) -> CycleResult:
    """Plan the four phases of a truck-loading cycle.

    Args:
        model: the excavator.
        script: a :class:`MotionScript`, a path, or None for the default script.
        mode: ``"min-time"`` (line search on each phase's duration, as the
            paper), ``"min-time-direct"`` (duration as a decision variable;
            much faster, same dense re-check) or ``"min-torque"`` (the
            script's durations).
        progress: optional callable ``progress(phase_name, message)``.
        initial: optional warm start, one object per phase with ``tf`` (s) and
            ``control_points`` ((control_points, 4), the script's spline), e.g. the
            phases of a :class:`CycleResult`: the solvers start from its free control
            points instead of the script's guess; min-time-direct and min-time (through
            its direct bracket, whose cost is counted in ``solve_time``) from its tf,
            min-torque keeps the script's tf.
        objective: None (each mode's own) or ``"min-energy"``: minimum engine energy through the circuit
            (:mod:`excavator_pin.energyobjective`); with mode min-torque at the script's durations, with
            min-time or min-time-direct at ``duration_cap`` x each phase's minimum time (the direct
            formulation's), warm-started from it. The result's mode is then "min-energy" and its
            provenance says which durations.
        duration_cap: the factor (>= 1) on the minimum time, for min-energy with a min-time mode.

    Returns:
        The :class:`CycleResult` (``success`` False, with each phase's message,
        when a phase fails).

    The whole cycle runs with ``script.options.blas_threads`` BLAS threads (1 by default; 0 leaves the
    process's setting alone), restored afterwards.
    """
    if mode not in MODES:
        raise ExcavatorPinError(f"mode must be one of {MODES}, got {mode!r}")
    if objective is not None and objective not in OBJECTIVES:
        raise ExcavatorPinError(f"objective must be None or one of {OBJECTIVES}, got {objective!r}")
    if objective is not None and not (np.isfinite(duration_cap) and duration_cap >= 1.0):
        raise ExcavatorPinError(f"duration_cap: expected a factor >= 1 of the minimum time, got {duration_cap!r}")
    if not isinstance(script, MotionScript):
        script = load_script(model, script)
    # the whole cycle with the solvers' BLAS threads (``[options] blas_threads``): between the solves too, where
    # an idle OpenBLAS pool's spinning threads would otherwise burn the other core (and count in the CPU time)
    with blas_threads(script.options.blas_threads):
        return _plan_loaded(model, script, mode, progress, initial, objective, duration_cap)


def _plan_loaded(model, script: MotionScript, mode, progress, initial, objective, duration_cap) -> CycleResult:
    """:func:`plan_cycle` of a loaded script (its arguments as there)."""
    soil_model = SoilModel.for_bucket(script.soil, script.terrain, model.bucket)
    results = []
    payload = 0.0
    if initial is not None and len(initial) != len(script.phases):
        raise ExcavatorPinError(f"initial: expected {len(script.phases)} phases, got {len(initial)}")
    held = unheld_dig_end(model, script)
    for k, spec in enumerate(script.phases):
        client = phase_client(
            model, spec.name, script, spec.start, spec.end, payload=payload, soil_model=soil_model, limits=spec.limits
        )
        bc = BoundaryConditions(spec.start, spec.end)
        guess = spec.guess()
        if progress is not None:
            progress(spec.name, "planning")
        labels = {
            "phase": spec.name,
            "start_label": getattr(spec, "start_label", "") or None,
            "end_label": getattr(spec, "end_label", "") or None,
        }
        x0, tf0 = (None, spec.tf) if initial is None else _warm_start(initial[k], script.options, spec.name)
        try:
            if spec.name == "dig" and held is not None:  # its end pose cannot be held with the load: at once
                r = failed_at_once(client, bc, spec, script, objective or mode, held)
                results.append(r)
                payload = least_payload(model, script)
                continue
            if objective == "min-energy" and mode == "min-torque":
                r = solve_min_energy(client, bc, spec.tf, options=script.options, guess=guess, x0=x0, **labels)
            elif objective == "min-energy":
                r = solve_min_energy_capped(
                    client, bc, tf0, cap=duration_cap, options=script.options, guess=guess, x0=x0, **labels
                )
            elif mode == "min-torque":
                r = solve_min_torque(client, bc, spec.tf, options=script.options, guess=guess, x0=x0, **labels)
            elif mode == "min-time-direct":
                r = solve_min_time_direct(client, bc, tf0, options=script.options, guess=guess, x0=x0, **labels)
            elif x0 is not None:
                d = solve_min_time_direct(client, bc, tf0, options=script.options, x0=x0, **labels)
                r = solve_min_time(client, bc, tf0, options=script.options, guess=guess, direct=d, **labels)
                r.solve_time += d.solve_time
                r.iterations += d.iterations
            else:

                def step(tf, ok, name=spec.name):
                    if progress is not None:
                        progress(name, f"tf {tf:.3f} s {'feasible' if ok else 'infeasible'}")

                r = solve_min_time(client, bc, spec.tf, options=script.options, guess=guess, progress=step, **labels)
        except ExcavatorPinError as exc:
            raise ExcavatorPinError(f"phase {spec.name!r}: {exc}") from None
        results.append(r)
        if spec.name == "dig":
            payload = min(r.swept_volume, model.bucket.capacity) * script.soil.gamma
    result = CycleResult(
        objective or mode,
        results,
        str(script.path) if script.path else "",
        script.truck,
        script.terrain.to_dict(),
    )
    result.provenance = provenance(model, script.path, objective or mode)
    if objective is not None:
        durations = "the script's" if mode == "min-torque" else f"{duration_cap:g} x min-time-direct"
        result.provenance["objective"] = {"objective": objective, "mode": mode, "durations": durations}
    result.warnings = list(getattr(script, "warnings", ()))
    result.energy = cycle_energy(model, result).to_dict()  # energy and fuel through the circuit model (power mode)
    result.hydraulics = hydraulics_record(client, script)
    return result


def hydraulics_record(client, script: MotionScript) -> dict:
    """How a cycle was planned: ``model``, ``work_mode`` (circuit), ``dig_fill`` and, with the circuit, the
    ``reserve`` its rows were held at (one number, or per phase when they differ) and ``reserves`` per phase."""
    record = {
        "model": client.hydraulics,
        "work_mode": client.work_mode if client.hydraulics == "circuit" else None,
        "dig_fill": bool(getattr(script, "dig_fill", True)),
    }
    if client.hydraulics == "circuit":  # the circuit's rows are held at reserve x their limits (Limits.reserve)
        reserves = {spec.name: float(getattr(spec.limits, "reserve", 1.0)) for spec in script.phases}
        vals = set(reserves.values())
        record["reserve"] = next(iter(vals)) if len(vals) == 1 else reserves
        record["reserves"] = reserves
    return record
