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
import json
import logging
import os
import shutil
import socket
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ExcavatorPinError
from .libraryindex import INDEX, IndexWriter, LibraryError, read_index
from .libraryspec import (
    LibrarySpec,
    Task,
    base_poses,
    task_script,
    tasks,
)
from .librarystore import MANIFEST as MANIFEST  # re-exported: the library's and the tests' import
from .librarystore import _locked, _model_files, _prepare, _store
from .outputs import dumps, write_json, write_text

__all__ = ["BuildReport", "LibraryError", "build_library", "read_index"]

log = logging.getLogger(__name__)

#: s to connect to a ``--scheduler`` and read its handshake
SCHEDULER_TIMEOUT_S = 20.0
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
