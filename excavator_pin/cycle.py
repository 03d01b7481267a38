"""Motion scripts and the truck-loading cycle planner.

A motion script (TOML, see ``models/excavator_30t/cycle.toml``) gives the
terrain, the soil (preset or fitted ``soil.json``), the truck (a box the
bucket passes above in every phase; see :mod:`excavator_pin.truck`), planner
options, constraint overrides ([constraints] for all phases, [PHASE.constraints]
for one) and, for ``dig``, ``lift``, ``dump`` and
``return``, the start and end bucket poses (or actuated coordinates), optional
via poses for the initial guess and a duration ``tf`` for minimum-torque mode.

Phases chain: each phase starts where the previous one ends (a given ``start``
must agree); the swept volume of the planned dig (capped at the bucket
capacity) times the soil density is the lift payload; during dump it falls
linearly with the bucket angle between the dump's start and end angles.

Units: SI (m, rad, s, m^3, kg, N, Pa, W).
"""

from __future__ import annotations

import csv
import json
import math
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .constraints import ExcavatorPhaseClient, Limits
from .errors import ExcavatorPinError, PoseError
from .kinematics import inverse_bucket_pose
from .model import ExcavatorModel
from .planner import PhaseResult, PlannerOptions, solve_min_time, solve_min_time_direct, solve_min_torque
from .soil import SoilModel, SoilParameters, Terrain, load_soil
from .spline import BoundaryConditions
from .truck import Truck

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "CycleResult",
    "MotionScript",
    "PhaseSpec",
    "ScriptError",
    "default_script_path",
    "load_script",
    "plan_cycle",
]

PHASE_ORDER = ("dig", "lift", "dump", "return")
MODES = ("min-time", "min-torque", "min-time-direct")


class ScriptError(ExcavatorPinError):
    """A motion script is invalid; the message names the file, table and field."""


@dataclass(frozen=True)
class PhaseSpec:
    """One phase of the script.

    Attributes:
        name: phase name.
        start, end: (4,) actuated coordinates qa (rad, m) at the ends.
        via: (K, 4) via configurations for the initial guess (may be empty).
        tf: duration (s) for minimum-torque mode.
        limits: this phase's constraint limits (the script's [constraints]
            with the phase's own [PHASE.constraints] on top).
    """

    name: str
    start: np.ndarray
    end: np.ndarray
    via: np.ndarray
    tf: float
    limits: Limits = field(default_factory=Limits)


@dataclass(frozen=True)
class MotionScript:
    """A validated motion script.

    Attributes:
        path: the file (None for scripts built in code).
        terrain: the ground.
        soil: soil parameters; soil_source: preset name or file.
        truck: the truck, as the keys of :class:`~excavator_pin.truck.Truck` with its defaults
            filled in ({} = no [truck] table, no truck).
        phases: the four :class:`PhaseSpec` in order.
        limits: constraint overrides.
        options: planner options.
    """

    path: Path | None
    terrain: Terrain
    soil: SoilParameters
    soil_source: str
    truck: dict
    phases: tuple[PhaseSpec, ...]
    limits: Limits
    options: PlannerOptions


def default_script_path(model: ExcavatorModel) -> Path:
    """The default cycle script shipped next to the model (``cycle.toml``)."""
    return model.folder / "cycle.toml"


def _pose(model: ExcavatorModel, raw, where: str) -> np.ndarray:
    if not isinstance(raw, dict):
        raise ScriptError(f"{where}: expected a table {{x, z, angle, swing}} or {{qa = [...]}}, got {raw!r}")
    if "qa" in raw:
        extra = sorted(set(raw) - {"qa"})
        if extra:
            raise ScriptError(f"{where}: give either qa = [...] or x, z, angle, swing, not both (also got {extra})")
        try:
            qa = np.asarray(raw["qa"], dtype=float)
        except (TypeError, ValueError):
            raise ScriptError(f"{where}: qa must be {model.na} numbers, got {raw['qa']!r}") from None
        if qa.shape != (model.na,) or not np.all(np.isfinite(qa)):
            raise ScriptError(f"{where}: qa must be {model.na} finite numbers, got {raw['qa']!r}")
        lo, hi = model.qa_lower, model.qa_upper
        if np.any(qa < lo) or np.any(qa > hi):
            raise ScriptError(f"{where}: qa {qa.tolist()} outside the range {lo.tolist()} .. {hi.tolist()}")
        return qa
    unknown = sorted(set(raw) - {"x", "z", "angle", "swing"})
    if unknown:
        raise ScriptError(f"{where}: unknown keys {unknown} (known: x, z, angle, swing, or qa)")
    missing = [k for k in ("x", "z", "angle") if k not in raw]
    if missing:
        raise ScriptError(f"{where}: missing {missing} (or give qa = [...])")
    try:
        vals = [float(raw["x"]), float(raw["z"]), float(raw["angle"]), float(raw.get("swing", 0.0))]
    except (TypeError, ValueError):
        raise ScriptError(f"{where}: x, z, angle, swing must be numbers") from None
    if not all(math.isfinite(v) for v in vals):
        raise ScriptError(f"{where}: x, z, angle, swing must be finite, got {vals}")
    try:
        return inverse_bucket_pose(model, vals)
    except PoseError as exc:
        raise ScriptError(f"{where}: unreachable pose: {exc}") from None


def load_script(model: ExcavatorModel, path: str | Path | None = None) -> MotionScript:
    """Read and validate a motion script (default: the model's ``cycle.toml``).

    Raises:
        ScriptError: naming the file, the table and the field.
    """
    path = Path(path) if path is not None else default_script_path(model)
    if not path.is_file():
        raise ScriptError(f"{path}: motion script not found")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScriptError(f"{path}: invalid TOML: {exc}") from None
    known = {"terrain", "soil", "truck", "options", "constraints", *PHASE_ORDER}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ScriptError(f"{path}: unknown tables {unknown} (known: {sorted(known)})")
    for name, val in raw.items():
        if not isinstance(val, dict):
            raise ScriptError(f"{path}: {name} must be a table [{name}], got {val!r}")
    for name, keys in (("terrain", {"points"}), ("soil", {"preset", "file"})):
        bad = sorted(set(raw.get(name, {})) - keys)
        if bad:
            raise ScriptError(f"{path}: [{name}] unknown keys {bad} (known: {sorted(keys)})")
    try:
        terrain = Terrain(np.asarray(raw.get("terrain", {}).get("points", [[-1e3, 0.0], [1e3, 0.0]]), dtype=float))
    except (ExcavatorPinError, ValueError) as exc:
        raise ScriptError(f"{path}: [terrain] points: {exc}") from None
    soil_t = raw.get("soil", {"preset": "loam"})
    if ("preset" in soil_t) == ("file" in soil_t):
        raise ScriptError(f"{path}: [soil] give exactly one of preset = NAME or file = PATH")
    chosen = soil_t.get("preset", soil_t.get("file"))
    if not isinstance(chosen, str) or not chosen:
        raise ScriptError(f"{path}: [soil] preset or file must be a non-empty string, got {chosen!r}")
    source = chosen if "preset" in soil_t else str(path.parent / chosen)
    try:
        soil = load_soil(source)
    except ExcavatorPinError as exc:
        raise ScriptError(f"{path}: [soil]: {exc}") from None
    opt_t = raw.get("options", {})
    known_opts = list(PlannerOptions.__dataclass_fields__)
    bad = sorted(set(opt_t) - set(known_opts))
    if bad:
        raise ScriptError(f"{path}: [options] unknown keys {bad} (known: {known_opts})")
    defaults = PlannerOptions()
    for k, v in opt_t.items():
        want_int = isinstance(getattr(defaults, k), int)
        ok = not isinstance(v, bool) and (isinstance(v, int) if want_int else isinstance(v, (int, float)))
        if not ok:
            kind = "a whole number" if want_int else "a number"
            raise ScriptError(f"{path}: [options] {k} must be {kind}, got {v!r}")
    try:
        options = PlannerOptions(**opt_t)  # converts to int / float
    except ExcavatorPinError as exc:
        raise ScriptError(f"{path}: [options]: {exc}") from None
    con_t = raw.get("constraints", {})

    def make_limits(table: dict, where: str) -> Limits:
        known_lim = list(Limits.__dataclass_fields__)
        bad = sorted(set(table) - set(known_lim))
        if bad:
            raise ScriptError(f"{path}: [{where}] unknown keys {bad} (known: {known_lim})")
        nonnum = [k for k, v in table.items() if isinstance(v, bool) or not isinstance(v, (int, float))]
        if nonnum:
            raise ScriptError(f"{path}: [{where}] {nonnum} must be numbers (SI units)")
        try:
            return Limits(**{k: float(v) for k, v in table.items()})
        except ExcavatorPinError as exc:
            raise ScriptError(f"{path}: [{where}]: {exc}") from None

    limits = make_limits(con_t, "constraints")
    phases = []
    prev_end = None
    for name in PHASE_ORDER:
        t = raw.get(name)
        if t is None:
            raise ScriptError(f"{path}: missing table [{name}]")
        bad = sorted(set(t) - {"start", "end", "via", "tf", "constraints"})
        if bad:
            raise ScriptError(f"{path}: [{name}] unknown fields {bad}")
        if "end" not in t:
            raise ScriptError(f"{path}: [{name}] field 'end' missing")
        end = _pose(model, t["end"], f"{path}: [{name}] end")
        if "start" in t:
            start = _pose(model, t["start"], f"{path}: [{name}] start")
            if prev_end is not None and np.max(np.abs(start - prev_end)) > 1e-3:
                raise ScriptError(f"{path}: [{name}] start does not match the end of the previous phase")
        elif prev_end is not None:
            start = prev_end
        else:
            raise ScriptError(f"{path}: [{name}] field 'start' missing (the first phase needs one)")
        via_raw = t.get("via", [])
        if not isinstance(via_raw, list):
            raise ScriptError(f"{path}: [{name}] via must be a list of poses")
        via = np.array([_pose(model, v, f"{path}: [{name}] via[{i}]") for i, v in enumerate(via_raw)]).reshape(
            -1, model.na
        )
        tf = t.get("tf", 4.0)
        if isinstance(tf, bool) or not isinstance(tf, (int, float)) or not (tf > 0 and math.isfinite(tf)):
            raise ScriptError(f"{path}: [{name}] tf must be a positive duration in s, got {tf!r}")
        own = t.get("constraints", {})
        if not isinstance(own, dict):
            raise ScriptError(f"{path}: [{name}] constraints must be a table, e.g. [{name}.constraints]")
        if name == "dig" and "clearance" in own:
            raise ScriptError(
                f"{path}: [dig.constraints] clearance: the bucket digs into the ground, so the "
                "clearance applies to lift, dump and return only"
            )
        phase_limits = make_limits({**con_t, **own}, f"{name}.constraints")
        phases.append(PhaseSpec(name, start, end, via, float(tf), phase_limits))
        prev_end = end
    truck_t = raw.get("truck")  # absent: no truck; present (even empty): the defaults of Truck fill in
    truck = {}
    if truck_t is not None:
        try:
            truck = asdict(Truck.from_dict(truck_t))
        except ExcavatorPinError as exc:
            raise ScriptError(f"{path}: [truck]: {exc}") from None
    return MotionScript(path, terrain, soil, source, truck, tuple(phases), limits, options)


@dataclass
class CycleResult:
    """A planned truck-loading cycle.

    Attributes:
        mode: "min-time" or "min-torque".
        phases: the four :class:`~excavator_pin.planner.PhaseResult`.
        script: path of the motion script.
        truck: the script's truck table; terrain: its points.
        success: every phase succeeded.
    """

    mode: str
    phases: list[PhaseResult]
    script: str = ""
    truck: dict = field(default_factory=dict)
    terrain: list = field(default_factory=list)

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

    def summary(self) -> dict:
        return {
            "mode": self.mode,
            "script": self.script,
            "success": self.success,
            "duration_s": self.duration,
            "objective_s": self.objective,
            "avg_sq_torque": self.avg_sq_torque,
            "solve_time_s": float(sum(p.solve_time for p in self.phases)),
            "truck": self.truck,
            "terrain": self.terrain,
            "phases": [p.summary() for p in self.phases],
        }

    def save(self, folder: str | Path) -> None:
        """Write ``result.json``, ``trajectory.csv`` and ``result.npz`` into ``folder``."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "result.json").write_text(json.dumps(self.summary(), indent=2, default=_json_default))
        arrays = {}
        for i, p in enumerate(self.phases):
            arrays.update(p.arrays(prefix=f"p{i}_"))
        np.savez_compressed(folder / "result.npz", **arrays)
        with open(folder / "trajectory.csv", "w", newline="") as fh:
            fh.write(
                "# excavator-pin planned cycle; units: t s, swing rad, strokes m, rates /s, swing torque N m, "
                "cylinder forces N, pressures Pa, flows m3/s, power W\n"
            )
            w = csv.writer(fh)
            names = ["swing", "boom", "arm", "bucket"]
            w.writerow(
                ["t", "phase"]
                + [f"qa_{n}" for n in names]
                + [f"qa_dot_{n}" for n in names]
                + [f"tau_{n}" for n in names]
                + [f"p_head_{n}" for n in names[1:]]
                + [f"p_rod_{n}" for n in names[1:]]
                + [f"flow_{n}" for n in names]
                + ["power_total"]
            )
            t0 = 0.0
            for p in self.phases:
                for k in range(len(p.t)):
                    if k == 0 and t0 > 0:
                        continue  # shared sample with the previous phase's end
                    row = [f"{t0 + p.t[k]:.5f}", p.phase]
                    row += [f"{x:.7g}" for x in (*p.qa[k], *p.qa_dot[k], *p.tau_a[k])]
                    row += [f"{x:.7g}" for x in (*p.p_head[k], *p.p_rod[k], *p.flow[k], p.power_total[k])]
                    w.writerow(row)
                t0 += p.tf

    @classmethod
    def load(cls, folder: str | Path) -> CycleResult:
        """Read a result written by :meth:`save`."""
        folder = Path(folder)
        for name in ("result.json", "result.npz"):
            if not (folder / name).is_file():
                raise ExcavatorPinError(f"{folder}: no {name} (not a result folder written by excavator-pin plan)")
        summary = json.loads((folder / "result.json").read_text())
        with np.load(folder / "result.npz") as data:
            arrays = {k: data[k] for k in data.files}
        phases = [PhaseResult.from_parts(s, arrays, prefix=f"p{i}_") for i, s in enumerate(summary["phases"])]
        return cls(
            summary["mode"], phases, summary.get("script", ""), summary.get("truck", {}), summary.get("terrain", [])
        )


def _json_default(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and math.isinf(x):
        return None
    raise TypeError(type(x))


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
) -> ExcavatorPhaseClient:
    """The planning client of one phase with the script's terrain, soil and limits.

    ``payload`` (kg) applies to lift and dump; for dump it falls between the
    bucket angles of ``q_start`` and ``q_end``. ``limits`` default to the
    script's global [constraints].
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
    )


def plan_cycle(
    model: ExcavatorModel,
    script: MotionScript | str | Path | None = None,
    mode: str = "min-time",
    *,
    progress=None,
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

    Returns:
        The :class:`CycleResult` (``success`` False, with each phase's message,
        when a phase fails).
    """
    if mode not in MODES:
        raise ExcavatorPinError(f"mode must be one of {MODES}, got {mode!r}")
    if not isinstance(script, MotionScript):
        script = load_script(model, script)
    soil_model = SoilModel.for_bucket(script.soil, script.terrain, model.bucket)
    results = []
    payload = 0.0
    for spec in script.phases:
        client = phase_client(
            model, spec.name, script, spec.start, spec.end, payload=payload, soil_model=soil_model, limits=spec.limits
        )
        bc = BoundaryConditions(spec.start, spec.end)
        guess = None
        if len(spec.via):
            guess = np.vstack([spec.start, spec.via, spec.end])
        if progress is not None:
            progress(spec.name, "planning")
        try:
            if mode == "min-torque":
                r = solve_min_torque(client, bc, spec.tf, options=script.options, guess=guess, phase=spec.name)
            elif mode == "min-time-direct":
                r = solve_min_time_direct(client, bc, spec.tf, options=script.options, guess=guess, phase=spec.name)
            else:

                def step(tf, ok, name=spec.name):
                    if progress is not None:
                        progress(name, f"tf {tf:.3f} s {'feasible' if ok else 'infeasible'}")

                r = solve_min_time(
                    client, bc, spec.tf, options=script.options, guess=guess, phase=spec.name, progress=step
                )
        except ExcavatorPinError as exc:
            raise ExcavatorPinError(f"phase {spec.name!r}: {exc}") from None
        results.append(r)
        if spec.name == "dig":
            payload = min(r.swept_volume, model.bucket.capacity) * script.soil.gamma
    return CycleResult(
        mode,
        results,
        str(script.path) if script.path else "",
        script.truck,
        script.terrain.points.tolist(),
    )
