"""A motion library's task scripts: the TOML a task is planned from, loaded, or built in memory for a query.

:class:`TaskScripts` holds, for one library (its model and base script), what a query needs of a task's
motion script (:func:`~excavator_pin.libraryspec.task_script`, the same text the build writes):

* :meth:`TaskScripts.load`: the text written to a scratch folder (memory, ``/dev/shm``, where there is one)
  and read by :func:`~excavator_pin.script.load_script`, with every check and the via poses (a polish's
  cold fallback starts from them);
* :meth:`TaskScripts.fast`: the same :class:`~excavator_pin.script.MotionScript` without writing and
  parsing the TOML (a query's generated motion needs its end poses, limits, truck and soil only).

Per-task values are cached (the poses' inverse kinematics and bucket angles, the truck's placement
check; :meth:`TaskScripts.forget` empties them, e.g. to time what a new task costs).

Units: SI (m, rad, s).
"""

from __future__ import annotations

import atexit
import json
import os
import shutil
import tempfile
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from .errors import ExcavatorPinError
from .kinematics import bucket_pose
from .librarycheck import wrap_angle
from .libraryindex import LibraryError
from .libraryspec import Task, soil_file, task_script, task_tables
from .script import load_script

__all__ = ["TaskScripts"]

#: a cache of per-task values is emptied when it holds more than this many entries
CACHE_LIMIT = 4096


class TaskScripts:
    """The task scripts of one library (see the module docstring).

    Args:
        model: the library's model; script: its base motion script; poses: the base script's poses
            (:func:`~excavator_pin.libraryspec.base_poses`); base: its task parameters
            (:func:`~excavator_pin.libraryspec.base_parameters`).
    """

    def __init__(self, model, script, poses: dict, base: dict) -> None:
        self.model, self.script, self.poses, self.base = model, script, poses, base
        self._tmp: Path | None = None  # where a task's script is written for load_script
        self._soils: dict = {}
        self._ik: dict = {}  # pose (x, z, angle, swing) -> qa: the dig's end and the return's end repeat
        self._angles: dict = {}  # qa bytes -> the bucket angle of that pose (rad), from the inverse kinematics
        self._placements: dict = {}  # the task's [truck] table (JSON) -> (its dict, placement problems)

    def forget(self) -> None:
        """Empty the caches of per-task values (inverse kinematics, bucket angles, truck placements)."""
        for cache in (self._ik, self._angles, self._placements):
            cache.clear()

    def text(self, task: Task) -> tuple[str, dict[str, bytes]]:
        """The motion script text of a task (and the files it names), as the build writes it."""
        return task_script(self.model, self.script, self.poses, task, self.base)

    def load(self, task: Task):
        """``(script, text, files)``: the task's script as :func:`load_script` reads its text (path None)."""
        text, files = self.text(task)
        if self._tmp is None:
            shm = "/dev/shm"  # memory: a file written and read on a disk costs milliseconds, there microseconds
            where = shm if os.path.isdir(shm) and os.access(shm, os.W_OK) else None
            self._tmp = Path(tempfile.mkdtemp(prefix="excavator-pin-query-", dir=where))
            atexit.register(shutil.rmtree, self._tmp, True)
        for name, data in files.items():
            (self._tmp / name).write_bytes(data)
        (self._tmp / "script.toml").write_text(text)
        script = load_script(self.model, self._tmp / "script.toml")
        return replace(script, path=None), text, files

    def fast(self, task: Task):
        """The task's MotionScript as :func:`load_script` gives it, without writing and parsing its TOML.

        The same poses (:func:`~excavator_pin.libraryspec.task_tables`), the same inverse kinematics and
        the checks a task can fail: an unreachable pose, a truck on the machine, a dig start under the
        ground. The load stays over the truck's box by construction (the lift and dump poses move and
        turn with the truck), so that check of the base script holds for every task. The via poses
        (initial guess only) are left out. ``tests/test_library.py`` compares it with load_script.

        Raises:
            LibraryError: naming the task and the pose or the truck.
        """
        from .kinematics import inverse_bucket_pose
        from .script import MAX_DIG_START_DEPTH
        from .soil import PRESETS, load_soil
        from .truck import Truck, machine_footprint, placement_problems

        model, base = self.model, self.script
        out, _ = task_tables(model, base, self.poses, task, self.base)
        where = "task " + ", ".join(f"{k} = {v!r}" for k, v in task.params.items())

        def qa(pose: dict, label: str) -> np.ndarray:
            v = (float(pose["x"]), float(pose["z"]), wrap_angle(pose["angle"]), wrap_angle(pose["swing"]))
            q = self._ik.get(v)
            if q is None:
                try:
                    q = inverse_bucket_pose(model, list(v))
                except ExcavatorPinError as exc:
                    raise LibraryError(f"{where}: [{label}] end: unreachable pose: {exc}") from None
                if len(self._ik) > CACHE_LIMIT:
                    self._ik.clear()
                    self._angles.clear()
                self._ik[v] = q
                self._angles[q.tobytes()] = v[2]  # the closed-form IK puts the bucket at exactly this angle
            return q

        phases, prev = [], None
        for spec in base.phases:
            tab = out[spec.name]
            start = qa(tab["start"], spec.name) if "start" in tab else prev
            end = qa(tab["end"], spec.name)
            limits = spec.limits
            if spec.name == "dig" and task.dig_depth > 0:  # the task's grade (libraryspec.task_tables)
                limits = replace(limits, max_dig_depth=float(task.dig_depth))
            phases.append(replace(spec, start=start, end=end, via=np.zeros((0, model.na)), limits=limits))
            prev = end
        dig = out["dig"]["start"]
        h = float(base.terrain.section(np.array(dig["x"]), dig["swing"])[0])
        if h - dig["z"] > MAX_DIG_START_DEPTH:
            raise LibraryError(f"{where}: [dig] start: the bucket tip is {h - dig['z']:.2f} m under the ground")
        truck = {}
        if "truck" in out:
            key = json.dumps(out["truck"], sort_keys=True)
            if key not in self._placements:  # the truck's check depends on the truck and the machine only
                if len(self._placements) > CACHE_LIMIT:
                    self._placements.clear()
                tr = Truck.from_dict(out["truck"])
                self._placements[key] = (asdict(tr), placement_problems(tr, machine_footprint(model)))
            truck, problems = self._placements[key]
            if problems:
                raise LibraryError(f"{where}: [truck]: " + "; ".join(problems))
            truck = dict(truck)
        if task.soil not in self._soils:  # a file: the library's copy of it (libraryspec.soil_file)
            self._soils[task.soil] = load_soil(task.soil if task.soil in PRESETS else soil_file(base.path, task.soil))
        return replace(
            base,
            path=None,
            soil=self._soils[task.soil],
            soil_source=task.soil,
            truck=truck,
            phases=tuple(phases),
            warnings=(),
        )

    def angle(self, qa: np.ndarray) -> float:
        """The bucket angle (rad) of the pose qa: from the inverse kinematics that gave it, else forward kinematics."""
        a = self._angles.get(np.asarray(qa, dtype=float).tobytes())
        return bucket_pose(self.model, qa).angle if a is None else a
