"""The motion library's specification: a base motion script, the plan modes and a grid of task parameters.

``SPEC.toml`` (the library is the full product of the grid's lists, times the modes)::

    script = "cycle.toml"           # optional, relative to SPEC.toml; default: the model's own cycle.toml
    model = "models/excavator_30t"  # optional, relative to SPEC.toml; default: the shipped 30 t machine
    modes = ["min-time"]            # any of min-time, min-time-direct, min-torque
    [grid]                          # each a non-empty list; a left-out parameter keeps the base script's value
    dig_x = [7.0, 7.6, 8.2]         # m
    dig_depth = [0.6, 1.0]          # m
    truck_swing = [1.2, 1.5708]     # rad
    truck_distance = [6.0]          # m
    soil = ["loam"]                 # presets or soil JSON files (relative to SPEC.toml)

Each parameter edits the base script as :mod:`excavator_pin.libraryscript` describes
(``dig_x``: the dig's start, its vias stretched; ``dig_depth``: the dig's grade
``max_dig_depth``; ``truck_swing``, ``truck_distance``: the truck and the lift's
and dump's ends; ``soil``: a preset or a soil file); a left-out parameter keeps
the base script's value (:func:`resolve_grid`), and :func:`tasks` is the modes
times the product of the grid's lists.

Each task's script is written out whole
(:func:`~excavator_pin.libraryscript.task_script`) and checked by
:func:`~excavator_pin.script.load_script` when it is planned, so a task the
checks refuse is a failed plan with that message. Before anything is planned
the grid is checked against the machine (:mod:`~excavator_pin.libraryranges`):
lengths beyond its reach or digging depth (mm for m) and a truck that would
stand on the machine are refused.

Units: SI (m, rad, s).
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ExcavatorPinError
from .kinematics import bucket_pose
from .model import ExcavatorModel
from .script import MotionScript, default_script_path, load_script
from .soil import PRESETS, load_soil

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "GRID_KEYS",
    "LibrarySpec",
    "LibrarySpecError",
    "Task",
    "base_parameters",
    "base_script",
    "load_spec",
    "resolve_grid",
    "tasks",
]

#: the task parameters, in the order of the grid and of a task's key
GRID_KEYS = ("dig_x", "dig_depth", "truck_swing", "truck_distance", "soil")
NUMERIC_KEYS = GRID_KEYS[:4]
MODES = ("min-time", "min-torque", "min-time-direct")
#: the units of the numeric parameters (for messages and the CLI)
UNITS = {"dig_x": "m", "dig_depth": "m", "truck_swing": "rad", "truck_distance": "m"}
#: names of :mod:`excavator_pin.libraryscript` (which imports this module), importable from here too
_SCRIPT_NAMES = frozenset(
    (
        "SOIL_COPIES",
        "Inline",
        "base_poses",
        "cold_plan_command",
        "soil_copy",
        "soil_file",
        "task_script",
        "task_tables",
        "toml_text",
    )
)


def __getattr__(name: str):
    # the task script's names live in excavator_pin.libraryscript; re-exported here lazily
    if name in _SCRIPT_NAMES:
        from . import libraryscript

        value = getattr(libraryscript, name)
        globals()[name] = value  # later look-ups are plain attribute reads
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class LibrarySpecError(ExcavatorPinError):
    """A library specification (SPEC.toml) is invalid; the message names the file and the field."""


@dataclass(frozen=True)
class Task:
    """One plan of the library: a mode and the task parameters (SI units; soil: preset name or file path)."""

    mode: str
    dig_x: float
    dig_depth: float
    truck_swing: float
    truck_distance: float
    soil: str

    @property
    def params(self) -> dict:
        """The task parameters as a dict (GRID_KEYS); ``dig_depth`` None: no grade (0 internally)."""
        p = {k: getattr(self, k) for k in GRID_KEYS}
        if p["dig_depth"] == 0:
            p["dig_depth"] = None
        return p

    @property
    def key(self) -> str:
        """A canonical text of the task (mode and parameters), its identity in the index.

        A task without a grade keeps ``dig_depth`` 0.0 here (its placeholder), so that the keys and
        folders of existing libraries stay the same.
        """
        return json.dumps({"mode": self.mode, **{k: getattr(self, k) for k in GRID_KEYS}}, sort_keys=True)

    @property
    def label(self) -> str:
        """The task for a person: ``min-time dig_x = 7.3 m, ..., soil loam`` (no grade: ``dig_depth none``)."""
        p = self.params
        nums = ", ".join(f"{k} = {p[k]:.10g} {UNITS[k]}" if p[k] is not None else f"{k} none" for k in NUMERIC_KEYS)
        return f"{self.mode} {nums}, soil {Path(self.soil).name if self.soil not in PRESETS else self.soil}"

    @property
    def folder(self) -> str:
        """The task's result folder, relative to the library: ``plans/MODE/HASH``."""
        return f"plans/{self.mode}/{hashlib.sha256(self.key.encode()).hexdigest()[:16]}"

    @classmethod
    def from_entry(cls, entry: dict) -> Task:
        p = entry["params"]
        return cls(entry["mode"], *(float(p[k] or 0.0) for k in NUMERIC_KEYS), str(p["soil"]))  # None: no grade


@dataclass
class LibrarySpec:
    """A validated library specification.

    Attributes:
        path: SPEC.toml (None for a spec built in code).
        model: model folder (None: the shipped default).
        script: base motion script (None: the model's cycle.toml).
        modes: plan modes.
        grid: parameter -> list of values (every GRID_KEYS entry; the base script's value where left out).
        given: the grid parameters SPEC.toml gives.
    """

    path: Path | None
    model: str | None
    script: Path | None
    modes: tuple[str, ...]
    grid: dict = field(default_factory=dict)
    given: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return {
            "spec": str(self.path) if self.path else None,
            "model": self.model,
            "script": str(self.script) if self.script else None,
            "modes": list(self.modes),
            "grid": self.grid,
            "given": list(self.given),
        }


def _where(path: Path | None) -> str:
    return str(path) if path is not None else "library spec"


def _numbers(values, where: str, key: str) -> list[float]:
    if not isinstance(values, list) or not values:
        raise LibrarySpecError(
            f"{where}: [grid] {key}: expected a non-empty list of numbers ({UNITS[key]}), got {values!r}"
        )
    out = []
    for i, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise LibrarySpecError(f"{where}: [grid] {key}[{i}] = {v!r}: expected a finite number ({UNITS[key]})")
        out.append(float(v))
    if len(set(out)) < len(out):
        raise LibrarySpecError(f"{where}: [grid] {key}: a value is repeated ({out})")
    lo = {"dig_x": 0.0, "dig_depth": 0.0, "truck_distance": 0.0}
    if key in lo and min(out) <= lo[key]:
        raise LibrarySpecError(f"{where}: [grid] {key}: every value must be > 0 {UNITS[key]}, got {out}")
    if key == "truck_swing" and max(abs(v) for v in out) > 2 * math.pi:
        bad = max(out, key=abs)
        raise LibrarySpecError(
            f"{where}: [grid] truck_swing = {bad:g} looks like degrees; give radians "
            f"({bad:g} deg = {math.radians(bad):.4f} rad)"
        )
    return sorted(out)


def load_spec(path: str | Path) -> LibrarySpec:
    """Read and check SPEC.toml (see the module docstring); the base script is not read here.

    Raises:
        LibrarySpecError: unknown keys, a mode that is not a plan mode, a grid entry that is not a
            non-empty list of distinct finite numbers (or of soil presets / files), a missing file.
    """
    path = Path(path)
    if path.is_dir():
        raise LibrarySpecError(f"{path}: is a folder; expected the library spec, a TOML file")
    if not path.is_file():
        raise LibrarySpecError(f"{path}: library spec not found (a TOML file)")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise LibrarySpecError(f"{path}: invalid TOML: {exc}") from None
    known = {"script", "model", "modes", "grid"}
    bad = sorted(set(raw) - known)
    if bad:
        raise LibrarySpecError(f"{path}: unknown keys {bad} (known: {sorted(known)})")
    base = path.parent
    files = {}
    for key in ("script", "model"):
        v = raw.get(key)
        if v is None:
            files[key] = None
            continue
        if not isinstance(v, str) or not v:
            raise LibrarySpecError(f"{path}: {key} must be a path (relative to the spec), got {v!r}")
        p = (base / v).resolve()
        if not p.exists():
            raise LibrarySpecError(f"{path}: {key} = {v!r}: {p} not found")
        files[key] = p
    modes = raw.get("modes", ["min-time"])
    if not isinstance(modes, list) or not modes or any(m not in MODES for m in modes):
        raise LibrarySpecError(f"{path}: modes = {modes!r}: expected a non-empty list out of {list(MODES)}")
    if len(set(modes)) < len(modes):
        raise LibrarySpecError(f"{path}: modes = {modes!r}: a mode is repeated")
    g = raw.get("grid", {})
    if not isinstance(g, dict):
        raise LibrarySpecError(f"{path}: grid must be a table [grid], got {g!r}")
    bad = sorted(set(g) - set(GRID_KEYS))
    if bad:
        raise LibrarySpecError(f"{path}: [grid] unknown keys {bad} (known: {list(GRID_KEYS)})")
    grid = {k: _numbers(g[k], str(path), k) for k in NUMERIC_KEYS if k in g}
    if "soil" in g:
        soils = g["soil"]
        if not isinstance(soils, list) or not soils or any(not isinstance(s, str) or not s for s in soils):
            raise LibrarySpecError(f"{path}: [grid] soil: expected a non-empty list of presets or files, got {soils!r}")
        resolved = []
        for s in soils:
            if s in PRESETS:
                resolved.append(s)
                continue
            p = (base / s).resolve()
            try:
                load_soil(p if p.is_file() else s)
            except ExcavatorPinError as exc:
                msg = str(exc).removeprefix(f"soil {s!r}: ")  # (said once)
                if not p.is_file():
                    msg += f" (a file is relative to the spec: no {p})"
                raise LibrarySpecError(f"{path}: [grid] soil {s!r}: {msg}") from None
            resolved.append(str(p))
        if len(set(resolved)) < len(resolved):
            raise LibrarySpecError(f"{path}: [grid] soil: a soil is repeated ({soils})")
        grid["soil"] = resolved
    model = str(files["model"]) if files["model"] else None
    return LibrarySpec(
        path.resolve(), model, files["script"], tuple(modes), grid, tuple(k for k in GRID_KEYS if k in g)
    )


def base_parameters(model: ExcavatorModel, script: MotionScript) -> dict:
    """The task parameters of the base script itself (GRID_KEYS; None where the script has none).

    ``dig_depth`` is the base's own ``[dig.constraints] max_dig_depth`` (None: no grade); the extra key
    ``dig_via_depth`` is the depth below the surface of its deepest dig via pose (None: none below it).
    """
    dig = script.phases[0]
    start = bucket_pose(model, dig.start)
    depth = None
    for qa in dig.via:
        p = bucket_pose(model, qa)
        d = float(script.terrain.section(p.x, p.swing)[0]) - p.z
        if d > 0 and (depth is None or d > depth):
            depth = d
    truck = script.truck or {}
    return {
        "dig_x": round(float(start.x), 9),
        "dig_depth": dig.limits.max_dig_depth,
        "dig_via_depth": None if depth is None else round(depth, 9),
        "truck_swing": float(truck["swing"]) if truck else None,
        "truck_distance": float(truck["distance"]) if truck else None,
        "soil": script.soil_source,
    }


def resolve_grid(spec: LibrarySpec, model: ExcavatorModel, script: MotionScript) -> dict:
    """The full grid: the spec's lists, and the base script's value (one) for each parameter left out.

    Raises:
        LibrarySpecError: the grid edits what the base script does not have (a truck, a dig via pose
            below the surface).
    """
    base = base_parameters(model, script)
    grid = dict(spec.grid)
    where = _where(spec.path)
    from .libraryranges import check_grid  # (it imports this module)

    check_grid(grid, model, script, where)  # reach, digging depth, a truck on the machine
    for k in GRID_KEYS:
        if k in grid:
            if base[k] is None and k != "dig_depth":  # a grade can be given to any dig
                need = "a [truck] table" if k.startswith("truck") else "a [dig] via pose below the terrain surface"
                raise LibrarySpecError(
                    f"{where}: [grid] {k}: the base script {script.path} has no {k}: it needs {need}"
                )
            continue
        if base[k] is None:
            grid[k] = [0.0]  # not edited: a placeholder that never reaches a script
        else:
            grid[k] = [base[k]]
    return grid


def tasks(spec: LibrarySpec, grid: dict) -> list[Task]:
    """Every task of the library: the modes times the full product of the grid (in a fixed order)."""
    import itertools

    return [Task(mode, *values) for mode in spec.modes for values in itertools.product(*(grid[k] for k in GRID_KEYS))]


def base_script(spec: LibrarySpec, model: ExcavatorModel) -> MotionScript:
    """The base motion script of the spec (default: the model's cycle.toml), loaded and checked."""
    return load_script(model, spec.script if spec.script is not None else default_script_path(model))
