"""The motion library's folder: made, resumed and locked; each finished plan's folder and its index entry.

What ``LIBDIR`` holds is described in :mod:`excavator_pin.librarybuild` (the build that writes it). This
module is the build's storage, in this process only (the workers never write ``LIBDIR``):

* :func:`_prepare`: a new library folder made whole beside its place and renamed into it (the model's
  files, the base script and each soil file of the grid copied in, the manifest), or an existing one
  checked against the spec (same model, same base script, the same soil files) and its index made whole
  (torn lines dropped, committed but unindexed folders recovered, staging leftovers removed);
* :func:`_locked`: the lock that keeps a second build of the same folder out;
* :func:`_store`: one finished plan's folder (``plans/MODE/HASH/``: what ``plan`` writes, the task's
  script, its BFGS matrices, ``entry.json``), staged and renamed into place, and its index entry
  (:func:`_entry`).

Units: SI (m, rad, s).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import tempfile
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .errors import ExcavatorPinError
from .libraryindex import HESSIANS, LibraryError, phase_hessians
from .libraryspec import (
    GRID_KEYS,
    LibrarySpec,
    Task,
    base_parameters,
    base_poses,
    soil_copy,
    task_script,
)
from .outputs import StagedFolder, write_json, write_text
from .provenance import model_fingerprint, package_version

MANIFEST = "library.json"
#: what a task folder holds (an older folder without marker may hold only these)
PLAN_FOLDER_FILES = (
    "result.json",
    "trajectory.csv",
    "result.npz",
    "script.toml",
    "entry.json",
    "hessians.npz",
    "soil.json",
    "terrain.*",
)
#: the largest model folder copied into the library and sent to the workers (bytes)
MAX_MODEL_BYTES = 20_000_000


def _model_files(model) -> dict[str, bytes]:
    folder = Path(model.folder)
    files = {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}
    size = sum(len(b) for b in files.values())
    if size > MAX_MODEL_BYTES:
        raise LibraryError(
            f"{folder}: the model folder holds {size / 1e6:.1f} MB; at most {MAX_MODEL_BYTES / 1e6:g} "
            "MB are copied into a library (move other files out of it)"
        )
    return files


def _script_data(text) -> dict | None:
    """A base script's TOML tables, without its comment header (which names the first mode and the source
    path: neither changes what is planned, so adding a mode or moving the package keeps the library)."""
    try:
        import tomllib
    except ImportError:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    try:
        return tomllib.loads(text)
    except (TypeError, AttributeError, ValueError):  # (TOMLDecodeError is a ValueError)
        return None


def _keep_soil(libdir: Path, soil: str, spec_path) -> None:
    """Copy a soil file into the library (``base/soils``, :func:`~excavator_pin.libraryspec.soil_copy`): its
    plans and queries read the copy. A file whose soil changed since its copy was made is refused."""
    from .soil import PRESETS, load_soil

    if soil in PRESETS:
        return
    copy = soil_copy(libdir / "base" / "script.toml", soil)
    if copy.is_file():
        if load_soil(copy) != load_soil(soil):
            raise LibraryError(
                f"{spec_path}: [grid] soil {soil}: the file changed since {libdir} planned with it (the library's "
                f"copy: {copy}); a changed soil is another soil: save it under another name"
            )
        return
    copy.parent.mkdir(parents=True, exist_ok=True)
    write_text(copy, Path(soil).read_text())


def _prepare(libdir: Path, spec: LibrarySpec):
    """Create or check LIBDIR; returns (model, base script, manifest)."""
    from .libraryspec import base_script, resolve_grid
    from .model import load_model
    from .script import load_script

    try:
        model = load_model(spec.model)
    except ExcavatorPinError as exc:  # (said with the spec's field: the folder alone does not say why it is read)
        raise LibraryError(f"{spec.path}: model = {spec.model}: {str(exc).removeprefix(f'{spec.model}: ')}") from None
    try:
        script = base_script(spec, model)
    except ExcavatorPinError as exc:
        what = f"script = {spec.script}" if spec.script is not None else f"the base script (the {model.name} cycle)"
        raise LibraryError(f"{spec.path}: {what}: {str(exc).removeprefix(f'{spec.script}: ')}") from None
    sha = model_fingerprint(model)
    manifest_path = libdir / MANIFEST
    if libdir.exists() and not libdir.is_dir():
        raise LibraryError(f"--out {libdir}: exists and is not a folder")
    old = None
    if manifest_path.is_file():
        try:
            old = json.loads(manifest_path.read_text())
        except ValueError as exc:
            raise LibraryError(f"{manifest_path}: not readable JSON ({exc})") from None
        if old.get("model", {}).get("sha256") != sha:
            raise LibraryError(
                f"--out {libdir}: holds a library of model {old.get('model', {}).get('name')!r} "
                f"({old.get('model', {}).get('folder')}); this spec plans {model.name} ({model.folder}) or its files "
                "changed: choose another --out"
            )
    elif libdir.is_dir() and any(libdir.iterdir()) and not _unfinished(libdir):
        raise LibraryError(f"--out {libdir}: exists, is not empty and holds no {MANIFEST}: not a motion library")
    grid = resolve_grid(spec, model, script)
    base = base_parameters(model, script)
    base_task = Task(spec.modes[0], *(base[k] if base[k] is not None else 0.0 for k in GRID_KEYS))
    text, files = task_script(model, script, base_poses(model, script), base_task, base)
    base_text = text.replace("one task of a motion library", "the base of a motion library", 1)
    if old is not None and _script_data(old.get("base_script", {}).get("text")) != _script_data(base_text):
        raise LibraryError(
            f"--out {libdir}: was built from another base script ({old.get('base_script', {}).get('source')}); "
            f"this spec's is {script.path}: choose another --out"
        )
    source = str(old.get("base_script", {}).get("source")) if old is not None else str(script.path)
    held = old.get("grid", {}) if old is not None else {}  # a grid that shrinks keeps what the library holds
    manifest = {
        "format": 1,
        "package_version": package_version(),
        "spec": spec.to_dict(),
        "modes": sorted(set(spec.modes) | set(old.get("modes", []) if old else [])),
        "grid": {k: sorted(set(v) | set(held.get(k, []))) for k, v in grid.items()},
        "build_grid": grid,
        "base": base,
        "model": {"name": model.name, "folder": str((libdir / "model").resolve()), "sha256": sha},
        "base_script": {"source": source, "text": base_text},
    }
    if old is None:  # made whole in a staging folder and renamed into place: a kill leaves no half library
        _create(libdir, _model_files(model), {**files, "script.toml": base_text.encode()}, grid["soil"], spec, manifest)
    else:
        for soil in grid["soil"]:
            _keep_soil(libdir, soil, spec.path)
        write_json(manifest_path, manifest)
    model = load_model(libdir / "model")  # queries and provenance use the library's copy
    script = load_script(model, libdir / "base" / "script.toml")
    return model, script, manifest


#: what a library folder holds before its manifest (a kill while an older version made it left these)
_SKELETON = {"model", "base", ".lock"}


def _unfinished(libdir: Path) -> bool:
    """Whether ``libdir`` holds only the start of a library an older build was killed while making (its model
    copy and base script, no manifest, no plan): it is removed and made again. Anything else is kept."""
    names = {p.name for p in libdir.iterdir()}
    head = libdir / "base" / "script.toml"
    if not names <= _SKELETON or "base" not in names:
        return False
    try:
        ours = head.read_text().startswith("# Motion script of the base of a motion library")
    except OSError:
        return False
    if ours:
        for name in ("model", "base"):
            shutil.rmtree(libdir / name, ignore_errors=True)
    return ours


def _create(libdir: Path, model_files: dict, base_files: dict, soils: list, spec: LibrarySpec, manifest: dict) -> None:
    """Write a new library (model copy, base script and its files, soil copies, manifest) in a staging folder
    beside ``libdir`` and rename it into place (onto ``libdir`` if that is an empty folder)."""
    try:
        libdir.parent.mkdir(parents=True, exist_ok=True)
        for stale in libdir.parent.glob(f".{libdir.name}.partial-*"):  # left by a kill
            shutil.rmtree(stale, ignore_errors=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{libdir.name}.partial-", dir=libdir.parent))
    except OSError as exc:
        raise LibraryError(f"--out {libdir}: cannot make a folder in {libdir.parent} ({exc.strerror})") from None
    try:
        for folder, content in (("model", model_files), ("base", base_files)):
            for name, data in content.items():
                (stage / folder / name).parent.mkdir(parents=True, exist_ok=True)
                (stage / folder / name).write_bytes(data)
        for soil in soils:
            _keep_soil(stage, soil, spec.path)
        write_json(stage / MANIFEST, manifest)
        if libdir.is_dir():
            (libdir / ".lock").unlink(missing_ok=True)
        try:
            os.replace(stage, libdir)
        except OSError as exc:
            raise LibraryError(f"--out {libdir}: could not be made ({exc}; another build made it meanwhile?)") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def _locked(libdir: Path):
    fh = open(libdir / ".lock", "w")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise LibraryError(f"{libdir}: another build of this library is running") from None
        yield
    finally:
        fh.close()


def _entry(task: Task, res: dict) -> dict:
    r = res["result"]
    e = {
        "key": task.key,
        "mode": task.mode,
        "params": task.params,
        "folder": task.folder if r is not None else None,
        "success": bool(r is not None and r.success),
        "duration_s": r.duration if r is not None else None,
        "objective_s": r.objective if r is not None else None,
        "solve_time_s": float(sum(p.solve_time for p in r.phases)) if r is not None else None,
        "wall_s": res["wall_s"],
        "cpu_s": res["cpu_s"],
        "message": res["error"] or (r.failure if r is not None else "") or "",
        "worker": res["worker"],
        "finished_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "phases": [],
    }
    if r is not None:
        e["phases"] = [
            {
                "phase": p.phase,
                "tf": p.tf,
                "success": p.success,
                "control_points": p.control_points.tolist(),
                # the optimisation grid the planner ended on (uniform samples and the ones it added): a polish
                # of a nearby task starts there instead of going through the same refinements
                "samples": _uniform_samples(p),
                "added_samples": [float(s) for s in getattr(p, "added_samples", ())],
                # the formulations whose final BFGS matrix the folder's hessians.npz holds (a polish starts there)
                "hessians": sorted(phase_hessians(p)),
            }
            for p in r.phases
        ]
    return e


def _uniform_samples(p) -> int | None:
    """The uniform optimisation grid (samples) a planned phase ended on (None when not known)."""
    m = getattr(p, "_samples", None)
    return int(m) if m is not None else None


def _store(libdir: Path, task: Task, res: dict, script_text: str, files: dict, model, manifest: dict) -> dict:
    """Write the task's folder (atomically) and return its index entry."""
    entry = _entry(task, res)
    r = res["result"]
    if r is None:
        return entry
    r.script = "script.toml"
    r.provenance["model"] = {**r.provenance.get("model", {}), **manifest["model"]}
    r.provenance["script"] = {"path": "script.toml", "sha256": hashlib.sha256(script_text.encode()).hexdigest()}
    r.provenance["library"] = {"libdir": str(libdir.resolve()), "task": task.params, "generated": False}
    target = libdir / task.folder
    target.parent.mkdir(parents=True, exist_ok=True)
    with StagedFolder(target, known=PLAN_FOLDER_FILES, marker=f"excavator-pin {package_version()} library build") as st:
        r.save(st.path)
        (st.path / "script.toml").write_text(script_text)
        mats = {f"{p.phase}__{kind}": h for p in r.phases for kind, h in phase_hessians(p).items()}
        if mats:
            np.savez(st.path / HESSIANS, **mats)
        for name, data in files.items():
            (st.path / name).write_bytes(data)
        write_json(st.path / "entry.json", entry)
        st.commit()
    return entry
