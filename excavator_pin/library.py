"""A motion library: optimal cycles planned over a grid of tasks, and near-optimal cycles from it in milliseconds.

Build it with :func:`~excavator_pin.librarybuild.build_library` (``excavator-pin library build``; the spec
format and how each task parameter edits the base script: :mod:`excavator_pin.libraryspec`), then::

    lib = MotionLibrary.load("LIBDIR")
    lib.fit()                                   # once: PCA + RBF per (mode, soil), stored in LIBDIR/fit
    r = lib.query(dig_x=7.3, dig_depth=0.8, truck_swing=1.4, truck_distance=6.1, soil="loam")
    r.success, r.failure                        # the generated motion, re-checked on the dense grid
    p = lib.query(..., polish=True)             # warm-started planner: a verified optimum

The generator is :mod:`excavator_pin.libraryfit`. A query builds the task's motion script exactly as the
build does, takes its end poses exactly, generates the free control points and durations, and re-checks
the motion like the planner does (:func:`~excavator_pin.recheck._finish`: every constraint on the grid
``dense_factor`` times denser than the optimisation grid, a NaN ratio a violation). ``success`` is True
only if every limit holds there; otherwise the phase's message names the limit, the time and the ratio.
Nothing is optimised, so a generated motion's duration is not proven minimal: ``polish=True`` gives the
planner's own verdict (``success`` only if it converged and the dense re-check passed).

Parameters outside the convex hull of the library's successful plans are refused unless
``extrapolate=True``; a parameter that does not vary in the library must be its one value (or
extrapolated); soils are categories (no interpolation between soils).

Units: SI (m, rad, s).
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import numbers
import os
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .cycle import CycleResult, hydraulics_record, phase_client
from .librarybuild import INDEX, MANIFEST, LibraryError, read_index
from .librarycheck import check_generated, retimed
from .libraryfit import GroupFit, group_file
from .libraryindex import read_hessians
from .librarypolish import polish_cycle, polish_starts
from .libraryranges import check_query_units, outside_fit, successful_values
from .libraryspec import NUMERIC_KEYS, UNITS, Task, base_parameters, base_poses
from .librarytask import TaskScripts
from .model import load_model
from .outputs import write_json, write_text
from .provenance import provenance
from .screening import blas_threads
from .script import load_script
from .soil import PRESETS, SoilModel
from .spline import SplineBasis
from .truck import Truck

__all__ = ["LibraryError", "MotionLibrary"]

log = logging.getLogger(__name__)

FIT_DIR = "fit"
#: the nearest training plans whose shapes, time-scaled, a min-time polish checks at a shorter duration
POLISH_NEIGHBOURS = 3


def _recheck_samples(opts, samples: int | None = None) -> int:
    """Samples of the re-check grid: ``dense_factor`` x the optimisation grid of ``samples`` (default: the script's)."""
    return opts.dense_factor * (max(samples or 0, opts.samples) - 1) + 1


def _unchecked(names: list[str], predicted: list) -> SimpleNamespace:
    """Generated phases as a polish's start takes them (``phases``: phase, control points, tf), not re-checked."""
    phases = [SimpleNamespace(phase=n, control_points=C, tf=tf) for n, (C, tf) in zip(names, predicted)]
    return SimpleNamespace(phases=phases, success=None, duration=sum(tf for _, tf in predicted))


#: the task parameters that must be > 0, as in a spec's [grid]
_POSITIVE = ("dig_x", "dig_depth", "truck_distance")


class MotionLibrary:
    """A built motion library (see the module docstring).

    Attributes:
        folder: LIBDIR; manifest: ``library.json``; entries: index entries by task key;
        model: the library's copy of the model; script: its base motion script.
    """

    def __init__(self, folder: Path, manifest: dict, entries: dict, model, script) -> None:
        self.folder, self.manifest, self.entries = folder, manifest, entries
        self.model, self.script = model, script
        self._base = base_parameters(model, script)
        self._poses = base_poses(model, script)
        self.fits: dict[tuple[str, str], GroupFit] = {}
        self._soil_models: dict = {}
        self._bases: dict = {}
        self._tasks = TaskScripts(model, script, self._poses, self._base)  # the tasks' scripts (cached poses)
        self._provenance: dict | None = None
        self._clients: dict = {}  # (phase, soil) -> the phase's client without the task's truck, payload, angles
        self._trucks: dict = {}  # the task's [truck] table (items) -> Truck
        self._libdir = str(Path(folder).resolve())
        self._hessians: dict = {}  # task key -> its plan's BFGS matrices (read_hessians)

    @classmethod
    def load(cls, folder: str | Path) -> MotionLibrary:
        """Open LIBDIR (and its stored fit, if any).

        Raises:
            LibraryError: not a library folder, or its index is damaged.
        """
        folder = Path(folder)
        if not (folder / MANIFEST).is_file():
            raise LibraryError(
                f"{folder}: no {MANIFEST}: not a motion library (build one with excavator-pin library "
                "build SPEC --out LIBDIR)"
            )
        try:
            manifest = json.loads((folder / MANIFEST).read_text())
        except ValueError as exc:
            raise LibraryError(f"{folder / MANIFEST}: not readable JSON ({exc})") from None
        entries, dropped = read_index(folder)
        if dropped:
            log.warning(
                "%s: %d torn or repeated index lines ignored (a build was interrupted)", folder / INDEX, dropped
            )
        model = load_model(folder / "model")
        script = load_script(model, folder / "base" / "script.toml")
        lib = cls(folder, manifest, entries, model, script)
        meta = folder / FIT_DIR / "fit.json"
        if meta.is_file():
            for g in json.loads(meta.read_text()).get("groups", []):
                lib.fits[(g["mode"], g["soil"])] = GroupFit.load(folder / FIT_DIR / g["file"])
        return lib

    # -- fitting -------------------------------------------------------------------------------------------

    def fit(self) -> dict:
        """Fit the generator of every (mode, soil) with successful plans; store it in ``LIBDIR/fit``.

        Returns:
            The summary written to ``fit/fit.json`` (per group: plans, varying parameters, PCA components
            kept per phase and their variance, leave-one-out duration errors).
        """
        span = self.model.qa_upper - self.model.qa_lower
        groups: dict[tuple[str, str], list] = {}
        for e in self.entries.values():
            if e["success"] and e.get("phases"):
                groups.setdefault((e["mode"], e["params"]["soil"]), []).append(e)
        if not groups:
            raise LibraryError(f"{self.folder}: no successful plans to fit (build the library first)")
        (self.folder / FIT_DIR).mkdir(exist_ok=True)
        summary = {"groups": []}
        self.fits = {}
        for (mode, soil), entries in sorted(groups.items()):
            entries.sort(key=lambda e: e["key"])
            g = GroupFit.fit(mode, soil, entries, span, self.script.options.degree)
            g.save(self.folder / FIT_DIR / group_file(mode, soil))
            self.fits[(mode, soil)] = g
            summary["groups"].append(
                {
                    "mode": mode,
                    "soil": soil,
                    "file": group_file(mode, soil),
                    "plans": len(entries),
                    "axes": g.axes,
                    "range": {a: [float(g.lo[i]), float(g.hi[i])] for i, a in enumerate(g.axes)},
                    "fixed": {k: None if k == "dig_depth" and v == 0 else v for k, v in g.fixed.items()},  # no grade
                    "components": {n: int(f.axes.shape[0]) for n, f in g.phases.items()},
                    "explained": {n: f.explained.tolist() for n, f in g.phases.items()},
                    "leave_one_out": g.leave_one_out(),
                }
            )
        write_json(self.folder / FIT_DIR / "fit.json", summary)
        return summary

    # -- tasks ---------------------------------------------------------------------------------------------

    def _task(self, params: dict, mode: str | None) -> Task:
        modes = self.manifest["modes"]
        mode = mode or modes[0]
        if mode not in modes:
            raise LibraryError(f"mode {mode!r}: the library {self.folder} holds {modes}")
        grid = self.manifest["grid"]
        vals = {}
        for k in NUMERIC_KEYS:
            v = params.get(k)
            if v is None:
                if len(grid[k]) != 1:
                    raise LibraryError(f"{k}: give a value ({UNITS[k]}); {successful_values(self.fits, mode, k, grid)}")
                v = grid[k][0]
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) or not np.isfinite(v):
                raise LibraryError(f"{k} = {v!r}: expected a finite number ({UNITS[k]})")  # (numpy's too)
            no_grade = k == "dig_depth" and v == 0 and grid[k] == [0.0]
            if k in _POSITIVE and v <= 0 and params.get(k) is not None and not no_grade:
                # as a spec's [grid], with extrapolate too (a grade <= 0 was generated, labelled "no grade");
                # 0 is a library without a grade's placeholder
                what = " (the dig's grade below the surface)" if k == "dig_depth" else ""
                raise LibraryError(f"{k} = {v:g} {UNITS[k]}: expected > 0 {UNITS[k]}{what}")
            vals[k] = float(v)
        soil = params.get("soil")
        if soil is not None and not isinstance(soil, (str, os.PathLike)):
            raise LibraryError(f"soil = {soil!r}: expected a preset name or a soil file of the library {grid['soil']}")
        soil = os.fspath(soil) if soil else (grid["soil"][0] if len(grid["soil"]) == 1 else None)
        if soil is None:
            raise LibraryError(f"soil: give one of {grid['soil']}")
        if soil not in PRESETS and Path(soil).is_file():
            soil = str(Path(soil).resolve())
        return Task(mode, vals["dig_x"], vals["dig_depth"], vals["truck_swing"], vals["truck_distance"], soil)

    def task_script(self, task: Task) -> tuple[str, dict[str, bytes]]:
        """The motion script text of a task (and the files it names), as the build writes it."""
        return self._tasks.text(task)

    def _load_task_script(self, task: Task):
        """``(script, text, files)``: the task's script read by load_script (:meth:`TaskScripts.load`)."""
        return self._tasks.load(task)

    def _fast_task_script(self, task: Task):
        """The task's script built in memory (:meth:`~excavator_pin.librarytask.TaskScripts.fast`).

        Raises:
            LibraryError: an unreachable pose, a truck on the machine, a dig start under the ground.
        """
        return self._tasks.fast(task)

    # -- queries -------------------------------------------------------------------------------------------

    def _group(self, task: Task, extrapolate: bool) -> tuple[GroupFit, np.ndarray]:
        if not self.fits:
            raise LibraryError(f"{self.folder}: not fitted yet (MotionLibrary.fit() or excavator-pin library fit)")
        g = self.fits.get((task.mode, task.soil))
        if g is None:
            have = sorted({s for m, s in self.fits if m == task.mode})
            raise LibraryError(
                f"soil {task.soil!r}: the library has no successful {task.mode} plans on it "
                f"(it has {have}); soils are not interpolated"
            )
        p = np.array([getattr(task, a) for a in g.axes])
        if not extrapolate:
            for k, v in g.fixed.items():
                if abs(getattr(task, k) - v) > 1e-9 * max(1.0, abs(v)):
                    if k == "dig_depth" and v == 0:  # 0: the placeholder of a library without a grade
                        raise LibraryError(
                            f"dig_depth = {task.dig_depth:g} m: the library has no grade (dig_depth none: neither "
                            "its spec nor its base script's [dig.constraints] max_dig_depth gives one); "
                            "extrapolate=True / --extrapolate to generate anyway"
                        )
                    raise LibraryError(
                        f"{k} = {getattr(task, k):.10g} {UNITS[k]}: the library has only {k} = {v:.10g} "
                        f"{UNITS[k]} (extrapolate=True / --extrapolate to generate anyway)"
                    )
            if not g.contains(p):
                rng = ", ".join(f"{a} {g.lo[i]:g} .. {g.hi[i]:g} {UNITS[a]}" for i, a in enumerate(g.axes))
                where = ", ".join(f"{a} = {p[i]:.10g}" for i, a in enumerate(g.axes))
                raise LibraryError(
                    f"{where}: outside the hull of the library's "
                    f"{len(g.keys)} successful {task.mode} plans ({rng}); extrapolate=True / --extrapolate to "
                    "generate anyway"
                )
        return g, p

    def query(
        self,
        *,
        dig_x: float | None = None,
        dig_depth: float | None = None,
        truck_swing: float | None = None,
        truck_distance: float | None = None,
        soil: str | None = None,
        mode: str | None = None,
        polish: bool = False,
        extrapolate: bool = False,
        retime: bool = False,
        search: bool = False,
        dense: bool = False,
    ) -> CycleResult:
        """A cycle for one task, generated from the library (or polished by the planner).

        Args:
            dig_x, dig_depth, truck_swing, truck_distance: the task (m, m, rad, m; see
                :mod:`excavator_pin.libraryspec`); a parameter the library does not vary may be left out.
            soil: a preset name or a soil file of the library (may be left out with one soil).
            mode: the library's mode to generate (default: the first of its modes by name, as
                ``manifest["modes"]`` lists them: min-time, min-time-direct, min-torque).
            polish: warm-start the planner from the generated motion, on the optimisation grid of the
                nearest training plan, and return its result (:mod:`excavator_pin.librarypolish`: with
                min-time the direct formulation's, labelled so, unless a shorter duration looks
                feasible; a phase whose polish fails is planned cold).
            dense: re-check each generated phase on the planner's re-check grid of the finest optimisation
                grid its nearest training plans ended on (``dense_factor`` x 61 or 121 samples where the
                planner refined them: what it checked those plans on) instead of the base one
                (``dense_factor`` x the script's samples); up to 4x the re-check's cost.
            search: with ``polish`` and min-time, always run min-time's line search below the polished
                duration (its proof from every start: about as slow as in a cold plan).
            extrapolate: generate outside the hull of the library's plans too.
            retime: slow each phase that breaks a limit down by the smallest factor (up to
                :data:`~excavator_pin.librarycheck.MAX_RETIME`) at which every limit holds
                (minimum-time modes; the message gives the factor); without it a generated motion
                is returned as generated.

        Returns:
            A :class:`~excavator_pin.cycle.CycleResult`. Generated: each phase's ``success`` says whether
            every constraint holds on the dense re-check grid, its message names a violated limit;
            ``provenance["library"]`` records the task, the query time and whether it was polished (a polish
            without ``retime`` or ``dense`` does not re-check the generated motion it starts from: its
            ``generated_success`` and ``recheck_samples`` are None).
            The task's script text is :meth:`task_script`; :meth:`save` writes both. The query runs with
            the base script's ``[options] blas_threads`` BLAS threads (1 by default), restored afterwards.

        Raises:
            LibraryError: unknown mode or soil, parameters outside the hull (without ``extrapolate``),
                not fitted.
        """
        # with the planner's BLAS threads (``[options] blas_threads`` of the base script, 1 by default): a
        # query's arrays are small, and the spinning threads of a 2-thread OpenBLAS pool count in its CPU time
        # (a query right after a 2-thread matrix product took 16-21 ms CPU against 7 ms without one)
        with blas_threads(self.script.options.blas_threads):
            t0 = time.perf_counter()
            params = {
                "dig_x": dig_x,
                "dig_depth": dig_depth,
                "truck_swing": truck_swing,
                "truck_distance": truck_distance,
                "soil": soil,
            }
            check_query_units(self.model, {k: params.get(k) for k in NUMERIC_KEYS})  # mm or degrees, named as such
            task = self._task(params, mode)
            if search and not (polish and task.mode == "min-time"):
                raise LibraryError(
                    "search=True / --search: min-time's line search below a polished duration needs polish=True / "
                    f"--polish and mode min-time (this query: polish {bool(polish)}, mode {task.mode})"
                )
            g, p = self._group(task, extrapolate)
            script = self._fast_task_script(task)  # a polish loads the full script only if a cold start needs it
            ends = [(s.start, s.end) for s in script.phases]
            generated = self._predict(g, p, ends)
            if retime and task.mode == "min-torque":
                raise LibraryError(
                    "retime=True / --retime: a min-torque motion keeps the script's durations; it cannot be slowed "
                    "down (retime is for min-time and min-time-direct)"
                )
            grids = None
            if dense:
                grids = [s.samples for s in self._starts(g, p, ends, CycleResult(task.mode, [], ""), finest=True)]
            if polish and not (retime or dense):
                # the polish starts from the generated phases and verifies its own result: the generated
                # motion's re-check (about 6 ms, 5 % of a polish) would tell nothing that is returned
                result = _unchecked([s.name for s in script.phases], generated)
            else:
                result = self._recheck(task, script, generated, retime, grids)
            gen_time = time.perf_counter() - t0
            record = {
                "libdir": self._libdir,
                "task": task.params,
                "generated": True,
                "polished": False,
                "query_time_s": gen_time,
                "extrapolated": bool(extrapolate and outside_fit(task, g, p)),  # the grade and fixed values too
                "retimed": {ph.phase: ph.tf / tf for ph, (_, tf) in zip(result.phases, generated) if ph.tf != tf},
                "dense": bool(dense),
                "recheck_samples": None  # not re-checked (a polish without retime or dense)
                if result.success is None
                else {
                    sp.name: _recheck_samples(script.options, grids[i] if grids else None)
                    for i, sp in enumerate(script.phases)
                },
            }
            if polish:
                t1 = time.perf_counter()
                starts, start_mode = self._polish_starts(task, g, p, ends, result)
                full = lambda: self._load_task_script(task)[0]  # noqa: E731 (its via poses: only for a cold start)
                polished = polish_cycle(self.model, script, task.mode, starts, search=search, full_script=full)
                record.update(
                    polished=True,
                    generated=False,
                    polish_time_s=time.perf_counter() - t1,
                    generated_success=result.success,
                    generated_duration_s=result.duration,
                    asked_mode=task.mode,
                    start_mode=start_mode,
                    solved=polished._polish,
                )
                result = polished
            result.script = "script.toml"
            if self._provenance is None:
                self._provenance = provenance(self.model, None, task.mode)
            result.provenance = {**self._provenance, "mode": result.mode}
            result.provenance["library"] = record
            result.warnings = list(script.warnings)
            result._library_task = task
            return result

    def _starts(self, g: GroupFit, p: np.ndarray, ends: list, generated: CycleResult, finest: bool = False):
        """Per phase, the polish's start (:func:`~excavator_pin.librarypolish.polish_starts`)."""
        return polish_starts(g, p, ends, generated, self.entries, POLISH_NEIGHBOURS, finest, self._matrices)

    def _polish_starts(self, task: Task, g: GroupFit, p: np.ndarray, ends: list, generated: CycleResult):
        """``(starts, mode)``: per phase where a polish starts, and the mode of the library plans it starts from.

        A min-time polish solves the direct formulation (:mod:`~excavator_pin.librarypolish`), so where the
        library also holds min-time-direct plans on the task's soil whose hull contains the task, it starts
        from those: their generated motion, grids and BFGS matrices (direct optima of the neighbouring
        tasks). The min-time plans are minimum-torque solutions at the line search's durations, smoother
        and slower than a direct optimum: from them the dig's polish took 87 SLSQP iterations where the
        direct plans' start took 14 (one task), 1.6x the CPU over 30 held-out tasks
        (``benchmarks/bench_library.py``). The shorter-duration check keeps the min-time plans' shapes.
        """
        starts = self._starts(g, p, ends, generated)
        d = self.fits.get(("min-time-direct", task.soil)) if task.mode == "min-time" else None
        if (
            d is None
            or d.axes != g.axes
            or any(abs(getattr(task, k) - v) > 1e-9 * max(1.0, abs(v)) for k, v in d.fixed.items())
            or not d.contains(p)
        ):
            return starts, task.mode
        names = [ph.phase for ph in generated.phases]
        direct = polish_starts(
            d,
            p,
            ends,
            _unchecked(names, self._predict(d, p, ends)),
            self.entries,
            POLISH_NEIGHBOURS,
            False,
            self._matrices,
        )
        for s, own in zip(direct, starts):
            s.neighbours, s.source = own.neighbours, "the library's min-time-direct motion"
        return direct, d.mode

    def _predict(self, g: GroupFit, p: np.ndarray, ends: list) -> list:
        """``g.predict(p, ends)`` with the control points clipped to the strokes' (and swing's) ranges, as the
        planner bounds its own: an interpolated control point can land just outside (1e-6 m on the 20 t
        machine), and the motion then cannot be evaluated at all; inside, the spline stays in range (its
        convex hull)."""
        lo, hi = self.model.qa_lower, self.model.qa_upper
        return [(np.clip(C, lo, hi), tf) for C, tf in g.predict(p, ends)]

    def _matrices(self, key: str) -> dict:
        """A training plan's final BFGS matrices by (phase, formulation) (cached; {} for a plan folder
        without ``hessians.npz``, e.g. a library built before they were stored)."""
        if key not in self._hessians:
            folder = (self.entries.get(key) or {}).get("folder")
            self._hessians[key] = read_hessians(self.folder / folder) if folder else {}
        return self._hessians[key]

    def _recheck(self, task: Task, script, generated: list, retime: bool = False, grids=None) -> CycleResult:
        """The generated phases as PhaseResults, re-checked on the dense grid like a plan (payload chained).

        ``retime``: a phase that breaks a limit is slowed down (its duration stretched, the path kept)
        by the smallest factor up to :data:`~excavator_pin.librarycheck.MAX_RETIME` at which every
        limit holds (:func:`~excavator_pin.librarycheck.retimed`); a limit that does not depend on the
        speed (clearance, truck, soil volume) is not helped by it, and the phase stays failed.
        """
        phases = []
        payload = 0.0
        for spec, (C, tf) in zip(script.phases, generated):
            client = self._client(script, spec, task.soil, payload)
            basis = self._basis(script.options, grids[len(phases)] if grids else None)
            r = check_generated(client, spec.name, task.mode, C, tf, script.options, basis)
            if retime and not r.success:
                r = retimed(client, spec.name, task.mode, C, tf, script.options, basis, r)
            phases.append(r)
            if spec.name == "dig":
                payload = min(r.swept_volume, self.model.bucket.capacity) * script.soil.gamma
        result = CycleResult(task.mode, phases, "script.toml", script.truck, script.terrain.to_dict())
        result.hydraulics = hydraulics_record(client, script)  # what it was checked with, as a plan records it
        return result

    def _client(self, script, spec, soil: str, payload: float):
        """The phase's planning client, as :func:`~excavator_pin.cycle.phase_client` builds it (cached).

        Built once per (phase, soil, the phase's limits) with the base script's terrain and hydraulics
        (a task does not change them), then copied with the task's truck, payload (kg) and, for the dump, the bucket
        angles of its end poses (from the inverse kinematics that gave them, else forward kinematics).
        ``tests/test_library.py`` checks its evaluation against a fresh ``phase_client``.
        """
        key = (spec.name, soil, spec.limits)
        base = self._clients.get(key)
        if base is None:
            if soil not in self._soil_models:
                self._soil_models[soil] = SoilModel.for_bucket(script.soil, script.terrain, self.model.bucket)
            soil_model = self._soil_models[soil]
            base = phase_client(
                self.model, spec.name, script, spec.start, spec.end, soil_model=soil_model, limits=spec.limits
            )
            self._clients[key] = base
        client = copy.copy(base)
        truck = tuple(sorted(script.truck.items())) if script.truck else None
        if truck is not None and truck not in self._trucks:
            self._trucks[truck] = Truck.from_dict(script.truck)
        client.truck = self._trucks.get(truck) if truck is not None else None
        client.payload = float(payload) if spec.name in ("lift", "dump") else 0.0
        if spec.name == "dump":
            client.dump_angles = (self._angle(spec.start), self._angle(spec.end))
        return client

    def _angle(self, qa: np.ndarray) -> float:
        return self._tasks.angle(qa)

    def _basis(self, opts, samples: int | None = None) -> SplineBasis:
        """The spline basis on the re-check grid of ``samples`` (default: the script's) uniform samples (cached)."""
        M = _recheck_samples(opts, samples)
        key = (opts.control_points, opts.degree, M)
        if key not in self._bases:
            self._bases[key] = SplineBasis(opts.control_points, opts.degree, np.linspace(0.0, 1.0, M))
        return self._bases[key]

    def save(self, result: CycleResult, folder: str | Path) -> list[str]:
        """Write a query's result (as :meth:`CycleResult.save`) and its task's ``script.toml`` into ``folder``."""
        folder = Path(folder)
        task = getattr(result, "_library_task", None)
        if task is None:
            raise LibraryError("save: not a result of MotionLibrary.query (it carries no task)")
        home = self.folder.resolve()
        if folder.resolve() == home or home in folder.resolve().parents:  # its base/, plans/ ... would be overwritten
            raise LibraryError(f"save: {folder} is inside the motion library {home}; save to a folder outside it")
        text, files = self.task_script(task)
        # the task's script is recorded by its SHA-256, so that `simulate` can tell an edited script.toml from
        # the one the motion was generated for; no path: it is the folder's own script.toml (the folder may be a
        # staging folder renamed afterwards)
        digest = hashlib.sha256(text.encode()).hexdigest()
        result.provenance = {**(result.provenance or {}), "script": {"path": None, "sha256": digest}}
        result.save(folder)
        write_text(folder / "script.toml", text)
        for name, data in files.items():
            (folder / name).write_bytes(data)
        return ["result.json", "trajectory.csv", "result.npz", "script.toml", *files]

    def describe(self) -> dict:
        """What the library holds: tasks, successes and failures per mode, the grid."""
        out = {"folder": str(self.folder), "grid": self.manifest["grid"], "modes": {}}
        for e in self.entries.values():
            m = out["modes"].setdefault(e["mode"], {"plans": 0, "failed": 0})
            m["plans"] += 1
            m["failed"] += not e["success"]
        out["fitted"] = sorted(f"{m}/{s}" for m, s in self.fits)
        return out
