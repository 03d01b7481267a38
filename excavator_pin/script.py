"""Motion scripts: reading and checking the TOML that describes a truck-loading cycle.

A motion script (TOML, see ``models/excavator_30t/cycle.toml``) gives the
terrain, the soil (preset or fitted ``soil.json``), the truck (a box the
bucket passes above in every phase; see :mod:`excavator_pin.truck`), planner
options, constraint overrides ([constraints] for all phases, [PHASE.constraints]
for one), the hydraulics the planner uses ([hydraulics]: ``model = "circuit" |
"table1"``, default the machine's ``[hydraulics] model``; ``work_mode = "power" |
"heavy" | "economy"``, the circuit's work mode, default ``"power"``) and, for
``dig``, ``lift``, ``dump`` and
``return``, the start and end bucket poses (or actuated coordinates), optional
via poses for the initial guess and a duration ``tf`` for minimum-torque mode.
``[dig] fill = false`` plans the paper's dig (the soil force, no payload);
the default ``true`` lets the bucket fill with the swept soil during the dig
(:class:`~excavator_pin.constraints.ExcavatorPhaseClient`'s ``dig_fill``).

Phases chain: each phase starts where the previous one ends (a given ``start``
must agree). :func:`load_script` refuses what cannot be meant (unknown keys,
degrees where radians are expected, a truck on the machine, a dump beside the
truck, a dig that must sweep more than the bucket holds, ...) and records
what is suspicious but possible in ``MotionScript.warnings``. The poses and the
constraint overrides are checked by :mod:`excavator_pin.scriptvalues` (its
names re-exported here). Planning is in :mod:`excavator_pin.cycle`.

Units: SI (m, rad, s, m^3, kg, N, Pa, W).
"""

from __future__ import annotations

import logging
import math
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .circuitspec import MODES as WORK_MODES
from .constraints import Limits
from .errors import ExcavatorPinError
from .kinematics import bucket_pose
from .model import ExcavatorModel
from .planner import PlannerOptions
from .scriptvalues import OVERRIDE_RANGE, OVERRIDES, ScriptError, check_overrides, script_pose  # noqa: F401
from .soil import SoilParameters, TerrainSurface, load_soil, terrain_from_dict
from .truck import Truck, machine_footprint, offset_from_box, placement_problems

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["PHASE_ORDER", "MotionScript", "PhaseSpec", "ScriptError", "default_script_path", "load_script"]

PHASE_ORDER = ("dig", "lift", "dump", "return")
#: how far (m) the bucket's load may be outside the truck's box footprint in a dump pose
DUMP_TOLERANCE = 0.1
#: how deep (m) the bucket tip may start a dig under the terrain
MAX_DIG_START_DEPTH = 0.5
#: the longest phase duration (s) a script may give (a longer one is a unit mistake, e.g. ms)
MAX_TF = 600.0

log = logging.getLogger(__name__)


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
        start_label, end_label: the script poses the ends are, for messages
            (e.g. ``"[dig] end (= [lift] start)"``): pass them to the solvers'
            ``start_label`` / ``end_label``.
    """

    name: str
    start: np.ndarray
    end: np.ndarray
    via: np.ndarray
    tf: float
    limits: Limits = field(default_factory=Limits)
    start_label: str = ""
    end_label: str = ""

    def guess(self) -> np.ndarray | None:
        """The solvers' initial path through the via poses, (K + 2, 4) from start to end; None without via poses."""
        return np.vstack([self.start, self.via, self.end]) if len(self.via) else None


@dataclass(frozen=True)
class MotionScript:
    """A validated motion script.

    Attributes:
        path: the file (None for scripts built in code).
        terrain: the world-fixed ground (a profile or a height grid).
        soil: soil parameters; soil_source: preset name or file.
        truck: the truck, as the keys of :class:`~excavator_pin.truck.Truck` with its defaults
            filled in ({} = no [truck] table, no truck).
        phases: the four :class:`PhaseSpec` in order.
        limits: constraint overrides.
        options: planner options.
        hydraulics: ``"circuit"`` or ``"table1"`` from ``[hydraulics] model``; None = the machine's
            ``[hydraulics] model``.
        work_mode: the circuit's work mode (``[hydraulics] work_mode``; power, heavy or economy).
        dig_fill: ``[dig] fill``: the bucket fills with the swept soil during the dig (False: the
            paper's dig, soil force only).
        warnings: implausible but accepted input (e.g. a swing beyond +-pi
            taken modulo 2 pi), each naming the file, table and field; also
            logged with ``logging.warning``.
    """

    path: Path | None
    terrain: TerrainSurface
    soil: SoilParameters
    soil_source: str
    truck: dict
    phases: tuple[PhaseSpec, ...]
    limits: Limits
    options: PlannerOptions
    warnings: tuple[str, ...] = ()
    hydraulics: str | None = None
    work_mode: str = "power"
    dig_fill: bool = True


def default_script_path(model: ExcavatorModel) -> Path:
    """The default cycle script shipped next to the model (``cycle.toml``)."""
    return model.folder / "cycle.toml"


def _check_dig_start(model: ExcavatorModel, path: Path, terrain: TerrainSurface, dig: PhaseSpec) -> None:
    """A dig starts at the surface: a start deep in the ground is a mistake (the soil there is not dug out)."""
    pose = bucket_pose(model, dig.start)
    h = float(terrain.section(np.array(pose.x), pose.swing)[0])
    if h - pose.z > MAX_DIG_START_DEPTH:
        raise ScriptError(
            f"{path}: {dig.start_label}: the bucket tip is {h - pose.z:.2f} m under the ground (tip z = "
            f"{pose.z:.2f} m, terrain {h:.2f} m at x = {pose.x:.2f} m, swing {pose.swing:.4f} rad); a dig starts "
            f"at the surface (at most {MAX_DIG_START_DEPTH:g} m in): raise that pose, or give the pit in [terrain]"
        )


def _load_centre(model: ExcavatorModel, qa: np.ndarray) -> tuple[float, float]:
    """Radius (m) and direction (rad) of the bucket's soil centroid at ``qa`` (Pinocchio's bucket frame)."""
    import pinocchio as pin

    from .closure import close_loops

    data = model.pin_model.createData()
    pin.framesForwardKinematics(model.pin_model, data, close_loops(model, qa))
    p = data.oMf[model.bucket_frame].act(np.asarray(model.bucket.soil_centroid, dtype=float))
    return float(math.hypot(p[0], p[1])), float(math.atan2(p[1], p[0]))


def _check_truck(model: ExcavatorModel, path: Path, truck: Truck, phases: list[PhaseSpec]) -> None:
    """The truck must stand clear of the machine, and the dump poses must hold the load over its box."""
    problems = placement_problems(truck, machine_footprint(model))
    if problems:
        raise ScriptError(f"{path}: [truck]: " + "; ".join(problems))
    dump = next(p for p in phases if p.name == "dump")
    for label, qa in ((dump.start_label, dump.start), (dump.end_label, dump.end)):
        r, theta = _load_centre(model, qa)
        du, dv = offset_from_box(truck, r, theta)
        if math.hypot(du, dv) > DUMP_TOLERANCE:
            raise ScriptError(
                f"{path}: {label}: the bucket's load (soil centroid at radius {r:.2f} m, swing {theta:.4f} rad) "
                f"is {math.hypot(du, dv):.2f} m outside the truck's box ({du:.2f} m radially, {dv:.2f} m "
                f"sideways; the box spans radius {truck.distance - 0.5 * truck.box_width:.2f} .. "
                f"{truck.distance + 0.5 * truck.box_width:.2f} m at swing {truck.swing:.4f} rad, "
                f"{truck.box_length:g} m long): move that pose over the box or correct [truck] "
                "(to dump on a spoil pile, leave out the [truck] table)"
            )


def load_script(model: ExcavatorModel, path: str | Path | None = None) -> MotionScript:
    """Read and validate a motion script (default: the model's ``cycle.toml``).

    Besides types, ranges and unknown keys, it refuses input that cannot be
    meant: an angle above 2 pi in magnitude (degrees), a ``min_volume`` above
    the bucket's heaped capacity, a truck whose box overlaps the machine's
    tracks or the circle its upper structure sweeps, and, with a truck, a
    dump pose whose load is not over the box (by more than
    :data:`DUMP_TOLERANCE`). Angles in (pi, 2 pi] are taken modulo 2 pi with a
    warning (:attr:`MotionScript.warnings`).

    Raises:
        ScriptError: naming the file, the table and the field.
    """
    warnings: list[str] = []
    given = path is not None
    path = Path(path) if given else default_script_path(model)
    if path.is_dir():
        raise ScriptError(f"{path}: is a folder, expected a motion script (TOML file)")
    if not path.is_file():
        if not given:
            raise ScriptError(
                f"{path}: the model {model.name} has no default motion script cycle.toml; give one with --script"
            )
        raise ScriptError(f"{path}: motion script not found")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScriptError(f"{path}: invalid TOML: {exc}") from None
    known = {"terrain", "soil", "truck", "options", "constraints", "hydraulics", *PHASE_ORDER}
    unknown = sorted(set(raw) - known)
    if unknown:
        hint = ""
        if "machine" in unknown:
            hint = "; this is a machine.toml: pass its folder as --model"
        raise ScriptError(f"{path}: unknown tables {unknown} (known: {sorted(known)}){hint}")
    for name, val in raw.items():
        if not isinstance(val, dict):
            raise ScriptError(f"{path}: {name} must be a table [{name}], got {val!r}")
    for name, keys in (
        ("terrain", {"points", "direction", "grid", "file", "interpolation"}),
        ("soil", {"preset", "file"}),
        ("hydraulics", {"model", "work_mode"}),
    ):
        bad = sorted(set(raw.get(name, {})) - keys)
        if bad:
            raise ScriptError(f"{path}: [{name}] unknown keys {bad} (known: {sorted(keys)})")
    try:
        terrain = terrain_from_dict(raw.get("terrain", {}), path.parent)  # no table: flat at z = 0
    except ExcavatorPinError as exc:
        raise ScriptError(f"{path}: [terrain] {str(exc).removeprefix('terrain ')}") from None
    soil_t = raw.get("soil", {"preset": "loam"})
    if ("preset" in soil_t) == ("file" in soil_t):
        raise ScriptError(f"{path}: [soil] give exactly one of preset = NAME or file = PATH")
    chosen = soil_t.get("preset", soil_t.get("file"))
    if not isinstance(chosen, str) or not chosen:
        raise ScriptError(f"{path}: [soil] preset or file must be a non-empty string, got {chosen!r}")
    source = chosen if "preset" in soil_t else str(path.parent / chosen)
    if "file" in soil_t and not Path(source).is_file():
        raise ScriptError(f"{path}: [soil] file = {chosen!r}: {source} not found (a soil JSON, relative to the script)")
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
    hydraulics, work_mode = _hydraulics(path, raw.get("hydraulics", {}))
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
            lim = Limits(**{k: float(v) for k, v in table.items()})
        except ExcavatorPinError as exc:
            raise ScriptError(f"{path}: [{where}]: {exc}") from None
        check_overrides(model, lim, f"{path}: [{where}]", warnings)
        cap = model.bucket.capacity
        if lim.min_volume is not None and lim.min_volume > cap * (1 + 1e-9):
            raise ScriptError(
                f"{path}: [{where}] min_volume = {lim.min_volume:g} m3 is more than the bucket holds (heaped "
                f"capacity {cap:g} m3, [bucket] capacity of {model.name}): the dig would sweep soil that spills; "
                f"give min_volume <= {cap:g} m3 or leave it out (default: the capacity)"
            )
        return lim

    limits = make_limits(con_t, "constraints")
    phases = []
    prev_end = None
    for name in PHASE_ORDER:
        t = raw.get(name)
        if t is None:
            raise ScriptError(f"{path}: missing table [{name}]")
        bad = sorted(set(t) - {"start", "end", "via", "tf", "constraints", *(("fill",) if name == "dig" else ())})
        if bad:
            raise ScriptError(f"{path}: [{name}] unknown fields {bad}")
        if "end" not in t:
            raise ScriptError(f"{path}: [{name}] field 'end' missing")
        end = script_pose(model, t["end"], f"{path}: [{name}] end", warnings)
        if "start" in t:
            start = script_pose(model, t["start"], f"{path}: [{name}] start", warnings)
            if prev_end is not None and np.max(np.abs(start - prev_end)) > 1e-3:
                raise ScriptError(
                    f"{path}: [{name}] start does not match [{phases[-1].name}] end (qa {np.round(start, 4).tolist()} "
                    f"vs {np.round(prev_end, 4).tolist()}): leave [{name}] start out, it chains"
                )
        elif prev_end is not None:
            start = prev_end
        else:
            raise ScriptError(f"{path}: [{name}] field 'start' missing (the first phase needs one)")
        via_raw = t.get("via", [])
        if not isinstance(via_raw, list):
            raise ScriptError(f"{path}: [{name}] via must be a list of poses")
        via = np.array(
            [script_pose(model, v, f"{path}: [{name}] via[{i}]", warnings) for i, v in enumerate(via_raw)]
        ).reshape(-1, model.na)
        tf = t.get("tf", 4.0)
        if isinstance(tf, bool) or not isinstance(tf, (int, float)) or not (tf > 0 and math.isfinite(tf)):
            raise ScriptError(f"{path}: [{name}] tf must be a positive duration in s, got {tf!r}")
        if tf > MAX_TF:
            hint = f"; it looks like ms: {tf:g} ms = {tf / 1e3:g} s" if tf / 1e3 <= MAX_TF else ""
            raise ScriptError(
                f"{path}: [{name}] tf = {tf:g} s: more than {MAX_TF:g} s for one phase of a loading cycle "
                f"(SI units: s{hint})"
            )
        own = t.get("constraints", {})
        if not isinstance(own, dict):
            raise ScriptError(f"{path}: [{name}] constraints must be a table, e.g. [{name}.constraints]")
        if name == "dig" and "clearance" in own:
            raise ScriptError(
                f"{path}: [dig.constraints] clearance: the bucket digs into the ground, so the "
                "clearance applies to lift, dump and return only"
            )
        phase_limits = make_limits({**con_t, **own}, f"{name}.constraints")
        k = PHASE_ORDER.index(name)
        start_label = f"[{PHASE_ORDER[k - 1]}] end (= [{name}] start)" if k else f"[{name}] start"
        end_label = f"[{name}] end" + (f" (= [{PHASE_ORDER[k + 1]}] start)" if k + 1 < len(PHASE_ORDER) else "")
        phases.append(PhaseSpec(name, start, end, via, float(tf), phase_limits, start_label, end_label))
        prev_end = end
    _check_dig_start(model, path, terrain, phases[0])
    truck_t = raw.get("truck")  # absent: no truck; present (even empty): the defaults of Truck fill in
    truck = {}
    if truck_t is not None:
        try:
            truck_obj = Truck.from_dict(truck_t)
        except ExcavatorPinError as exc:
            raise ScriptError(f"{path}: [truck]: {exc}") from None
        _check_truck(model, path, truck_obj, phases)
        truck = asdict(truck_obj)
    for w in warnings:
        log.warning("%s", w)
    fill = raw["dig"].get("fill", True)
    if not isinstance(fill, bool):
        raise ScriptError(
            f"{path}: [dig] fill = {fill!r}: expected true (the bucket fills during the dig) or false (the paper's "
            "dig, no payload)"
        )
    return MotionScript(
        path, terrain, soil, source, truck, tuple(phases), limits, options, tuple(warnings), hydraulics, work_mode, fill
    )


def _hydraulics(path: Path, table: dict) -> tuple[str | None, str]:
    """``[hydraulics] model`` (None = the machine's) and ``work_mode`` of a script, checked."""
    kind = table.get("model")
    if kind is not None and kind not in ("circuit", "table1"):
        raise ScriptError(
            f'{path}: [hydraulics] model = {kind!r}: expected "circuit" or "table1" (leave it out for the '
            "machine's [hydraulics] model)"
        )
    mode = table.get("work_mode", "power")
    if mode not in WORK_MODES:
        raise ScriptError(
            f"{path}: [hydraulics] work_mode = {mode!r}: expected one of {', '.join(repr(m) for m in WORK_MODES)}"
        )
    if mode != "power" and kind == "table1":
        raise ScriptError(
            f'{path}: [hydraulics] work_mode = {mode!r} with model = "table1": the Table-1 hydraulics have no '
            "work modes (one power limit); use the circuit or leave work_mode out"
        )
    return kind, mode
