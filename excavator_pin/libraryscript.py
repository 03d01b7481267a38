"""A motion library's task script: the base motion script edited with one task's parameters.

:func:`task_script` writes the script of one :class:`~excavator_pin.libraryspec.Task` (the grid of
``SPEC.toml``, :mod:`excavator_pin.libraryspec`) as TOML text, with the files it names (soil JSON,
terrain survey). How each parameter edits the base script (poses given as ``qa`` in the base are
converted to bucket poses x, z, angle, swing first; everything else — terrain, [options],
[constraints], durations ``tf``, bucket angles — is kept):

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
  scaled too, so that the deepest is at ``dig_depth``: ``z' = h - (h - z)
  dig_depth / d_via`` (``h`` the surface height under the via pose, ``d_via``
  the base's deepest via depth). Left out of the grid: the base's own grade
  (none, unless it sets one).
* ``truck_swing`` (rad): ``[truck] swing``, and the swing of ``[lift] end`` and
  ``[dump] end`` (their offsets from the base truck swing kept).
* ``truck_distance`` (m): ``[truck] distance`` (swing axis to box centre); the
  tip x of ``[lift] end`` and ``[dump] end`` moves by the same amount, so the
  load stays over the box.
* ``soil``: ``[soil] preset = NAME`` or ``[soil] file = PATH`` (the library's
  copy of a soil file, :func:`soil_file`, written beside the script as
  ``soil.json``).

Each task's script is written out whole (:func:`task_script`) and checked by
:func:`~excavator_pin.script.load_script` when it is planned, so a task the
checks refuse is a failed plan with that message. Poses are written rounded to
1e-9 m / rad.

Units: SI (m, rad, s).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import sys
from pathlib import Path

from .kinematics import bucket_pose
from .libraryspec import LibrarySpecError, Task
from .model import ExcavatorModel
from .script import PHASE_ORDER, MotionScript
from .soil import PRESETS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "SOIL_COPIES",
    "Inline",
    "base_poses",
    "cold_plan_command",
    "soil_copy",
    "soil_file",
    "task_script",
    "task_tables",
    "toml_text",
]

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
        task: the task; base: :func:`~excavator_pin.libraryspec.base_parameters` of the base script.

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
