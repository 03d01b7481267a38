"""Building a motion library: every task of a spec planned on a Dask cluster, stored at once, resumable.

The library folder ``LIBDIR``:

* ``library.json``: the manifest (spec, full grid, model name and hash, the base script's hash); ``grid``
  holds every value of every build (a query must give a parameter that varies there), ``build_grid`` the
  last spec's;
* ``model/``: a copy of the model's files, ``base/script.toml``: the base script, self-contained (the
  queries and the fit read these, so the library does not depend on the original folders);
* ``plans/MODE/HASH/``: one result folder per finished plan, as ``excavator-pin plan`` writes it
  (``result.json``, ``trajectory.csv``, ``result.npz``) plus the task's motion script ``script.toml``
  (named in ``result.json`` as ``script``) and ``entry.json``, its index entry; written in a staging
  folder and renamed into place (:class:`~excavator_pin.outputs.StagedFolder`);
* ``index.jsonl``: one JSON line per finished task (parameters, success, duration, objective, solve time,
  message, the phases' durations and spline control points), appended after its folder is in place, with
  ``flush`` and ``fsync``.

Resuming: a build reads the index (a torn last line, from a kill during its write, is dropped), adds the
entries of folders that were committed but not yet indexed (a kill between the two), rewrites the index
atomically without duplicates, and plans only the tasks that have no entry (``retry_failed``: also those
whose entry failed). Staging folders left by a kill are deleted. A lock file keeps a second build of the
same folder out.

Distribution: the plans run as Dask tasks (``dask.distributed``), on a ``LocalCluster`` of ``workers``
single-threaded processes or on the cluster of a scheduler address. Each task carries the task's script
text and the files it names; the model's files are scattered to the workers once. So the workers need the
package installed, not a shared file system: only this process writes ``LIBDIR``. A worker that dies
loses only its running task, which Dask runs again elsewhere (up to its ``allowed-failures``; then the task
is recorded as failed with Dask's message).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import logging
import os
import shutil
import socket
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .errors import ExcavatorPinError
from .libraryindex import HESSIANS, INDEX, IndexWriter, LibraryError, phase_hessians, read_index
from .libraryspec import (
    GRID_KEYS,
    LibrarySpec,
    Task,
    base_parameters,
    base_poses,
    soil_copy,
    task_script,
    tasks,
)
from .outputs import StagedFolder, dumps, write_json, write_text
from .provenance import model_fingerprint, package_version

__all__ = ["BuildReport", "LibraryError", "build_library", "read_index"]

log = logging.getLogger(__name__)

MANIFEST = "library.json"
#: s to connect to a ``--scheduler`` and read its handshake
SCHEDULER_TIMEOUT_S = 20.0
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
#: failure messages a BuildReport keeps (the index has them all)
MAX_FAILURES = 5


# -- the worker side ----------------------------------------------------------------------------------------

_MODELS: dict = {}  # model hash -> loaded model, per worker process


def _worker_model(files: dict[str, bytes], sha: str):
    from .model import load_model

    if sha not in _MODELS:
        folder = Path(tempfile.mkdtemp(prefix="excavator-pin-model-"))
        for name, data in files.items():
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            (folder / name).write_bytes(data)
        _MODELS[sha] = load_model(folder)
    return _MODELS[sha]


def plan_task(task: Task, script: str, files: dict[str, bytes], model: dict) -> dict:
    """Plan one task (runs on a Dask worker): returns ``{"result", "error", "wall_s", "cpu_s", "worker"}``.

    ``model`` is ``{"files": {name: bytes}, "sha256": hash}``. A task whose script the checks refuse, or
    whose planning raises, gives ``result`` None and the message in ``error``.
    """
    from .cycle import plan_cycle
    from .script import load_script

    t0, c0 = time.perf_counter(), time.process_time()
    out = {"result": None, "error": None, "worker": socket.gethostname()}
    with contextlib.suppress(ImportError, ValueError):
        from distributed import get_worker

        out["worker"] = get_worker().address
    folder = Path(tempfile.mkdtemp(prefix="excavator-pin-task-"))
    try:
        m = _worker_model(model["files"], model["sha256"])
        for name, data in files.items():
            (folder / name).write_bytes(data)
        (folder / "script.toml").write_text(script)
        out["result"] = plan_cycle(m, load_script(m, folder / "script.toml"), task.mode)
    except ExcavatorPinError as exc:
        out["error"] = " ".join(str(exc).replace(str(folder) + os.sep, "").split())
    except Exception as exc:  # a bug or a numerical failure: recorded with the task, the build goes on
        out["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    out["wall_s"], out["cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
    return out


# -- the driver ---------------------------------------------------------------------------------------------


@dataclass
class BuildReport:
    """What a build did.

    Attributes:
        libdir: the library folder; total: tasks in the library; skipped: already in the index;
        planned: finished in this run (succeeded + failed); failed: of which failed; lost: not finished
        (interrupted); wall_s: wall time of this run's planning (s); workers: worker processes;
        task_wall_s / task_cpu_s: per successful plan, wall and CPU time on its worker (s), without each
        worker's first plan (its warm-up: imports, the numba kernels loaded or compiled), which is in
        warmup_wall_s / warmup_cpu_s (also only if it succeeded: a failed plan, e.g. one the script check
        refused in milliseconds, says nothing about the cost of a plan); failures: the first few
        ``(task and folder, message)`` of this run's failed plans (:attr:`Task.label`, ``plans/MODE/HASH``);
        recovered: entries taken from committed folders the index lacked; missing: successful entries whose
        folder was gone, planned again.
    """

    libdir: Path
    total: int = 0
    skipped: int = 0
    planned: int = 0
    failed: int = 0
    wall_s: float = 0.0
    workers: int = 0
    recovered: int = 0
    missing: int = 0
    dropped: int = 0
    task_wall_s: list = field(default_factory=list)
    task_cpu_s: list = field(default_factory=list)
    warmup_wall_s: list = field(default_factory=list)
    warmup_cpu_s: list = field(default_factory=list)
    failures: list = field(default_factory=list)

    @property
    def throughput(self) -> float:
        """Successful plans per second per worker over this run (0 without any)."""
        return self.succeeded / self.wall_s / max(self.workers, 1) if self.wall_s > 0 else 0.0

    @property
    def succeeded(self) -> int:
        """Plans of this run that succeeded."""
        return self.planned - self.failed

    def cost(self, plans: int = 10_000, workers: int = 1, cpu: bool = False) -> float:
        """Wall time (s) of ``plans`` plans on ``workers`` workers at the measured mean per-plan wall time.

        ``cpu``: at the mean per-plan CPU time instead (what a worker with a core of its own would take; the
        wall time includes waiting for a core when other jobs share the machine). Scheduling overhead and
        the driver's writes (tens of ms per plan) are not included.
        """
        times = (self.task_cpu_s or self.warmup_cpu_s) if cpu else (self.task_wall_s or self.warmup_wall_s)
        if not times:
            return float("nan")
        return plans * sum(times) / len(times) / workers

    def to_dict(self) -> dict:
        wall, cpu = self.task_wall_s or self.warmup_wall_s, self.task_cpu_s or self.warmup_cpu_s  # (all warm-ups)
        n = len(wall)
        return {
            "libdir": str(self.libdir),
            "total": self.total,
            "skipped": self.skipped,
            "planned": self.planned,
            "failed": self.failed,
            "failures": [list(f) for f in self.failures],
            "recovered": self.recovered,
            "missing": self.missing,
            "workers": self.workers,
            "wall_s": self.wall_s,
            "plans_per_s_per_worker": self.throughput,
            "mean_plan_wall_s": sum(wall) / n if n else None,
            "mean_plan_cpu_s": sum(cpu) / n if n else None,
            "warmup_plans": len(self.warmup_wall_s),
            "warmup_wall_s": self.warmup_wall_s,
            "warmup_cpu_s": self.warmup_cpu_s,
            "cost_10000_plans_s": {str(w): self.cost(10_000, w) for w in (1, 2, 16, 64, 256)},
            "cost_10000_plans_cpu_s": {str(w): self.cost(10_000, w, cpu=True) for w in (1, 2, 16, 64, 256)},
        }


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


def check_scheduler_address(scheduler: str) -> None:
    """Refuse a ``--scheduler`` that is not a Dask address (``tcp://host:port``, ``host:port``, ``tls://...``)."""
    from distributed.comm import registry
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, loc = parse_address(scheduler)
        registry.get_backend(scheme)
        if scheme in ("tcp", "tls"):
            parse_host_port(loc)
    except (ValueError, TypeError) as exc:
        raise LibraryError(
            f"--scheduler {scheduler!r}: expected a Dask scheduler address such as tcp://host:8786 ({exc})"
        ) from None


def _probe_scheduler(scheduler: str, timeout: float) -> None:
    """Connect to ``scheduler`` and read its handshake within ``timeout`` s (Dask's own connect waits for the
    handshake of a server that does not speak its protocol forever, or reads its bytes as a frame length)."""
    import asyncio
    import concurrent.futures

    from distributed.comm import connect

    async def probe() -> None:
        comm = await connect(scheduler, timeout=timeout)
        await comm.close()

    what = f"--scheduler {scheduler}"
    try:  # on a thread of its own: the caller may be inside an event loop (a notebook)
        with concurrent.futures.ThreadPoolExecutor(1) as pool:
            pool.submit(lambda: asyncio.run(asyncio.wait_for(probe(), timeout))).result()
    except (TimeoutError, asyncio.TimeoutError):
        raise LibraryError(
            f"{what}: no Dask scheduler answered there within {timeout:g} s (is it the scheduler's port, e.g. 8786, "
            "not its dashboard's 8787?)"
        ) from None
    except OSError as exc:
        raise LibraryError(f"{what}: cannot connect to a Dask scheduler there ({exc})") from None
    except (ValueError, TypeError, MemoryError, EOFError, KeyError, AttributeError) as exc:
        got = "its reply is not a Dask message" if isinstance(exc, MemoryError) else f"{type(exc).__name__}: {exc}"
        raise LibraryError(
            f"{what}: the server there does not speak Dask's protocol ({got}; is it the scheduler's port, e.g. 8786?)"
        ) from None


def _cluster(workers: int, scheduler: str | None):
    """A Dask client: of the cluster at ``scheduler``, or of a new LocalCluster (returned too, to close)."""
    from distributed import Client, LocalCluster

    if not log.isEnabledFor(logging.INFO):  # distributed sets its own loggers to INFO when imported
        logging.getLogger("distributed").setLevel(logging.ERROR)
    if scheduler:
        check_scheduler_address(scheduler)
        _probe_scheduler(scheduler, SCHEDULER_TIMEOUT_S)
        try:
            client = Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT_S:g}s")
        except (OSError, TimeoutError) as exc:
            raise LibraryError(f"--scheduler {scheduler}: cannot connect to a Dask scheduler there ({exc})") from None
        try:
            client.wait_for_workers(1, timeout=SCHEDULER_TIMEOUT_S)
        except (TimeoutError, OSError):
            client.close()
            raise LibraryError(
                f"--scheduler {scheduler}: the scheduler has no workers (none joined within {SCHEDULER_TIMEOUT_S:g} "
                f"s; start them with: dask worker {scheduler} --nthreads 1)"
            ) from None
        return client, None
    try:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",  # the scheduler's HTTP routes on a free local port, no dashboard
            scheduler_kwargs={"dashboard": False},
            silence_logs=logging.ERROR,
        )
    except (OSError, RuntimeError, TimeoutError) as exc:
        raise LibraryError(f"the local Dask cluster of {workers} workers did not start: {exc}") from None
    return Client(cluster), cluster


def build_library(
    spec: LibrarySpec,
    libdir: str | Path,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    retry_failed: bool = False,
    progress: Callable[[dict], None] | None = None,
) -> BuildReport:
    """Plan every task of ``spec`` that ``libdir`` does not hold yet (see the module docstring).

    Args:
        spec: the library spec (:func:`~excavator_pin.libraryspec.load_spec`).
        libdir: the library folder (created; an existing one must be a library of the same model and
            base script; its grid may differ, e.g. grow).
        workers: processes of the local cluster (ignored with ``scheduler``).
        scheduler: address of a running Dask scheduler (e.g. ``tcp://host:8786``).
        retry_failed: plan again the tasks whose entry failed.
        progress: called with ``{"done", "failed", "remaining", "total"}`` (counts of this library)
            after each stored plan and once at the start.

    Returns:
        A :class:`BuildReport`.
    """
    if workers < 1:
        raise LibraryError(f"--workers: expected a whole number >= 1, got {workers}")
    if scheduler:
        check_scheduler_address(scheduler)  # before LIBDIR is made
    libdir = Path(libdir)
    model, script, manifest = _prepare(libdir, spec)
    rep = BuildReport(libdir)
    with _locked(libdir):
        for stale in libdir.glob("plans/*/.*.partial-*"):
            shutil.rmtree(stale, ignore_errors=True)
        entries, rep.dropped = read_index(libdir)
        every = tasks(spec, manifest["build_grid"])  # this spec's tasks ("grid": every build's values)
        rep.total = len(every)
        for t in every:  # committed folders whose entry did not reach the index
            ef = libdir / t.folder / "entry.json"
            if t.key not in entries and ef.is_file():
                with contextlib.suppress(ValueError, OSError):
                    e = json.loads(ef.read_text())
                    if e.get("key") == t.key:
                        entries[t.key] = e
                        rep.recovered += 1
        for k, e in list(entries.items()):  # a successful plan whose folder is gone (deleted, a partial copy)
            if e["success"] and not (e.get("folder") and (libdir / e["folder"] / "result.json").is_file()):
                del entries[k]
                rep.missing += 1
        if retry_failed:
            entries = {k: e for k, e in entries.items() if e["success"]}
        write_text(libdir / INDEX, "".join(dumps(e) + "\n" for e in entries.values()))
        todo = [t for t in every if t.key not in entries]
        rep.skipped = rep.total - len(todo)
        keys = {t.key for t in every}
        counts = {
            "done": sum(1 for k, e in entries.items() if k in keys),
            "failed": sum(1 for k, e in entries.items() if k in keys and not e["success"]),
            "total": rep.total,
        }
        counts["remaining"] = rep.total - counts["done"]
        if progress is not None:
            progress(dict(counts))
        if not todo:
            return rep
        base = manifest["base"]
        poses = base_poses(model, script)
        jobs = {t.key: (t, *task_script(model, script, poses, t, base)) for t in todo}
        writer = IndexWriter(libdir)
        client, cluster = _cluster(workers, scheduler)
        t0 = time.perf_counter()
        try:
            rep.workers = max(len(client.scheduler_info().get("workers", {})), 1) if scheduler else workers
            mfiles = client.scatter(
                {"files": _model_files(model), "sha256": manifest["model"]["sha256"]}, broadcast=True, hash=False
            )
            from distributed import as_completed

            futures = {}
            seen: set = set()  # workers that have returned a plan (their first is a warm-up)
            for key, (t, text, files) in jobs.items():
                fut = client.submit(
                    plan_task, t, text, files, mfiles, key=f"plan-{t.folder.rsplit('/', 1)[-1]}", pure=False
                )
                futures[fut] = key
            for fut in as_completed(list(futures)):
                t, text, files = jobs[futures[fut]]
                try:
                    res = fut.result()
                except Exception as exc:  # the task's workers died (KilledWorker) or it could not run
                    res = {
                        "result": None,
                        "error": f"the Dask task failed: {type(exc).__name__}: {exc}",
                        "wall_s": None,
                        "cpu_s": None,
                        "worker": None,
                    }
                entry = _store(libdir, t, res, text, files, model, manifest)
                writer.append(entry)
                rep.planned += 1
                rep.failed += not entry["success"]
                if not entry["success"] and len(rep.failures) < MAX_FAILURES:
                    rep.failures.append((f"{t.label} ({t.folder})", entry["message"]))
                if res["wall_s"] is not None:
                    first = res["worker"] not in seen
                    seen.add(res["worker"])
                if res["wall_s"] is not None and entry["success"]:  # failed plans are not a plan's cost
                    (rep.warmup_wall_s if first else rep.task_wall_s).append(res["wall_s"])
                    (rep.warmup_cpu_s if first else rep.task_cpu_s).append(res["cpu_s"])
                counts["done"] += 1
                counts["failed"] += not entry["success"]
                counts["remaining"] -= 1
                if progress is not None:
                    progress(dict(counts))
        finally:
            rep.wall_s = time.perf_counter() - t0
            writer.close()
            with contextlib.suppress(Exception):
                client.close()
            if cluster is not None:
                with contextlib.suppress(Exception):
                    cluster.close()
        write_json(libdir / "build.json", rep.to_dict())
    return rep
