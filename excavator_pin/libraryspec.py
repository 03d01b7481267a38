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

How each parameter edits the base script (poses given as ``qa`` in the base are
converted to bucket poses x, z, angle, swing first; everything else — terrain,
[options], [constraints], durations ``tf``, bucket angles — is kept):

* ``dig_x`` (m): the tip x of ``[dig] start``, and of ``[return] end`` when the
  base closes the cycle there (else the return's end x moves by the same
  amount). The dig's via poses are stretched horizontally between the dig's
  end (kept) and its new start: ``x' = x_end + (x - x_end) (dig_x - x_end) /
  (x_start - x_end)``.
* ``dig_depth`` (m): the dig's grade, ``[dig.constraints] max_dig_depth``: no
  point of the bucket outline goes deeper than this below the terrain surface
  during the dig (:class:`~excavator_pin.constraints.Limits`, the ``dig_depth``
  row). It binds only where the unconstrained optimal dig would go deeper (the
  30 t cycle's digs reach about 0.6-0.8 m); a shallower grade makes the dig
  longer (the swept volume must still reach ``min_volume``). When the base has
  a dig via pose below the surface, the via depths (the initial guess) are
  scaled too, so that the deepest is at ``dig_depth``. Left out of the grid:
  the base's own grade (none, unless it sets one).
* ``truck_swing`` (rad): ``[truck] swing``, and the swing of ``[lift] end`` and
  ``[dump] end`` (their offsets from the base truck swing kept).
* ``truck_distance`` (m): ``[truck] distance`` (swing axis to box centre); the
  tip x of ``[lift] end`` and ``[dump] end`` moves by the same amount, so the
  load stays over the box.
* ``soil``: ``[soil] preset = NAME`` or ``[soil] file = PATH``.

Each task's script is written out whole (:func:`task_script`) and checked by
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
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ExcavatorPinError
from .kinematics import bucket_pose
from .model import ExcavatorModel
from .script import PHASE_ORDER, MotionScript, default_script_path, load_script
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
    "load_spec",
    "task_script",
    "tasks",
    "toml_text",
]

#: the task parameters, in the order of the grid and of a task's key
GRID_KEYS = ("dig_x", "dig_depth", "truck_swing", "truck_distance", "soil")
NUMERIC_KEYS = GRID_KEYS[:4]
MODES = ("min-time", "min-torque", "min-time-direct")
#: the units of the numeric parameters (for messages and the CLI)
UNITS = {"dig_x": "m", "dig_depth": "m", "truck_swing": "rad", "truck_distance": "m"}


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


# -- the task's script ---------------------------------------------------------------------------------------

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


class Inline(dict):
    """A dict that :func:`toml_text` writes as an inline table (e.g. a pose ``{ x = ..., z = ... }``)."""


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"not a TOML value: {type(v).__name__}")


def _toml_key(k: str) -> str:
    return k if _BARE.match(k) else json.dumps(k)


def toml_text(data: dict, header: str = "") -> str:
    """TOML text of a dict (top-level scalars and arrays, then tables; sub-tables of tables as [a.b])."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]

    def table(name: str, t: dict) -> None:
        plain = {k: v for k, v in t.items() if not isinstance(v, dict) or isinstance(v, Inline)}
        subs = {k: v for k, v in t.items() if isinstance(v, dict) and not isinstance(v, Inline)}
        if name:
            lines.append("")
            lines.append(f"[{name}]")
        lines.extend(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in plain.items())
        for k, v in subs.items():
            table(f"{name}.{_toml_key(k)}" if name else _toml_key(k), v)

    table("", data)
    return "\n".join(lines).lstrip("\n") + "\n"


def _pose(model: ExcavatorModel, qa) -> dict:
    p = bucket_pose(model, qa)
    return {"x": float(p.x), "z": float(p.z), "angle": float(p.angle), "swing": float(p.swing)}


def _rounded(pose: dict) -> Inline:
    """A pose for the script text: 1e-9 m / rad is far below any tolerance, and reads better."""
    return Inline({k: round(float(v), 9) + 0.0 for k, v in pose.items()})


def base_poses(model: ExcavatorModel, script: MotionScript) -> dict:
    """The base script's poses as bucket poses: ``{phase: {"start", "end", "via": [...]}}``."""
    return {
        s.name: {"start": _pose(model, s.start), "end": _pose(model, s.end), "via": [_pose(model, q) for q in s.via]}
        for s in script.phases
    }


_RAW: dict = {}  # (path, mtime, size) -> the parsed base script (a query builds a task script per call)


def _raw(path: Path) -> dict:
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _RAW:
        _RAW.clear()
        _RAW[key] = tomllib.loads(path.read_text())
    return _RAW[key]  # read-only: task_tables copies what it changes (a deep copy cost ~1 ms per query)


#: the folder beside a library's base script (``LIBDIR/base/soils``) holding its copies of the soil files
SOIL_COPIES = "soils"


def soil_copy(base_script: str | Path, soil: str) -> Path:
    """Where a library keeps its copy of the soil file ``soil`` (the task's soil, an absolute path: its identity
    in the index), beside its base script ``base_script`` (``LIBDIR/base/script.toml``)."""
    return Path(base_script).parent / SOIL_COPIES / f"{hashlib.sha256(soil.encode()).hexdigest()[:16]}.json"


def soil_file(base_script: str | Path | None, soil: str) -> Path:
    """The file a task's soil is read from: the library's copy (:func:`soil_copy`) where it holds one, so that a
    moved or edited original changes nothing; else the file itself (a library built before copies were kept).

    Raises:
        LibrarySpecError: neither exists.
    """
    if base_script is not None:
        copy = soil_copy(base_script, soil)
        if copy.is_file():
            return copy
    path = Path(soil)
    if not path.is_file():
        raise LibrarySpecError(
            f"soil file {soil} (a soil of the library's plans): not found, and the library holds no copy of it "
            f"(built before soil files were copied into {SOIL_COPIES}/): put the file back at that path"
        )
    return path


def task_tables(
    model: ExcavatorModel, script: MotionScript, poses: dict, task: Task, base: dict
) -> tuple[dict, dict[str, bytes]]:
    """The tables of one task's motion script (as :func:`task_script` writes them) and the files it names.

    Poses are :class:`Inline` dicts ``{x, z, angle, swing}`` (m, rad); ``out["truck"]`` is the full truck.
    """
    raw = _raw(Path(script.path))
    files: dict[str, bytes] = {}
    out: dict = {}
    terrain = dict(raw.get("terrain", {}))
    if "file" in terrain:
        src = Path(script.path).parent / terrain["file"]
        terrain["file"] = "terrain" + src.suffix
        files[terrain["file"]] = src.read_bytes()
    if terrain:
        out["terrain"] = terrain
    soil = task.soil
    if soil in PRESETS:
        out["soil"] = {"preset": soil}
    else:
        files["soil.json"] = soil_file(script.path, soil).read_bytes()
        out["soil"] = {"file": "soil.json"}
    truck = dict(script.truck) if script.truck else None
    lift_dump_dx = lift_dump_dswing = 0.0
    if truck is not None:
        lift_dump_dx = task.truck_distance - truck["distance"]
        lift_dump_dswing = task.truck_swing - truck["swing"]
        truck["distance"], truck["swing"] = task.truck_distance, task.truck_swing
        out["truck"] = truck
    for name in ("options", "constraints"):
        if raw.get(name):
            out[name] = dict(raw[name])
    ph = {
        k: {kk: (dict(vv) if isinstance(vv, dict) else [dict(p) for p in vv]) for kk, vv in v.items()}
        for k, v in poses.items()
    }
    dig = ph["dig"]
    x0, xe = dig["start"]["x"], dig["end"]["x"]
    closes = all(abs(ph["return"]["end"][k] - dig["start"][k]) < 1e-6 for k in ("x", "z", "angle", "swing"))
    dx = task.dig_x - x0
    for v in dig["via"]:
        v["x"] = xe + (v["x"] - xe) * (task.dig_x - xe) / (x0 - xe) if abs(x0 - xe) > 1e-9 else v["x"] + dx
    dig["start"]["x"] = task.dig_x
    ph["return"]["end"] = dict(dig["start"]) if closes else {**ph["return"]["end"], "x": ph["return"]["end"]["x"] + dx}
    if task.dig_depth > 0 and base.get("dig_via_depth"):  # 0: the placeholder of a base without a grade
        k = task.dig_depth / base["dig_via_depth"]
        for v in dig["via"]:
            h = float(script.terrain.section(v["x"], v["swing"])[0])
            if h - v["z"] > 0:
                v["z"] = h - (h - v["z"]) * k
    for name in ("lift", "dump"):
        e = ph[name]["end"]
        e["x"] += lift_dump_dx
        e["swing"] += lift_dump_dswing
    for spec in script.phases:
        t = {"start": _rounded(ph[spec.name]["start"])} if spec.name == PHASE_ORDER[0] else {}
        t["end"] = _rounded(ph[spec.name]["end"])
        if ph[spec.name]["via"]:
            t["via"] = [_rounded(v) for v in ph[spec.name]["via"]]
        t["tf"] = float(spec.tf)
        own = dict(raw.get(spec.name, {}).get("constraints") or {})
        if spec.name == "dig" and task.dig_depth > 0:
            own["max_dig_depth"] = float(task.dig_depth)
        if own:
            t["constraints"] = own
        out[spec.name] = t
    return out, files


def cold_plan_command(script: str, mode: str, model: ExcavatorModel, out: str = "") -> str:
    """The ``excavator-pin plan`` command that plans a task's script cold as the library did: its mode (plan's
    default is min-time) and the library's model (plan's default is the shipped machine)."""
    import shlex

    cmd = (
        f"excavator-pin plan --script {shlex.quote(str(script))} --mode {mode} --model {shlex.quote(str(model.folder))}"
    )
    return cmd + (f" --out {shlex.quote(str(out))}" if out else "")


def task_script(
    model: ExcavatorModel, script: MotionScript, poses: dict, task: Task, base: dict
) -> tuple[str, dict[str, bytes]]:
    """The motion script of one task: the base script with the task's parameters (see the module docstring).

    Args:
        model: the machine; script: the base script (loaded); poses: :func:`base_poses` of it;
        task: the task; base: :func:`base_parameters` of the base script.

    Returns:
        ``(text, files)``: the TOML text, and the files it names (soil JSON, terrain survey) by the
        plain names the text uses, to be written beside it.
    """
    out, files = task_tables(model, script, poses, task, base)
    params = ", ".join(f"{k} = {'none' if v is None else repr(v)}" for k, v in task.params.items())
    header = (
        f"Motion script of one task of a motion library (excavator-pin library build), mode {task.mode}.\n"
        f"Base script: {script.path}\nTask: {params}\n"
        f"SI units: m, rad, s. Plan it cold with: {cold_plan_command('THIS_FILE', task.mode, model)}"
    )
    return toml_text(out, header), files


def base_script(spec: LibrarySpec, model: ExcavatorModel) -> MotionScript:
    """The base motion script of the spec (default: the model's cycle.toml), loaded and checked."""
    return load_script(model, spec.script if spec.script is not None else default_script_path(model))
