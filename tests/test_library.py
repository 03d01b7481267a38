"""The motion library: spec and task scripts, a build killed with SIGKILL and resumed, the generator, polish.

One small library (3 x 2 tasks, min-time-direct, one worker) is built by the command line in a module
fixture, killed with SIGKILL after its first stored plan and run again; the other tests use it.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from excavator_pin.cycle import CycleResult, phase_client, plan_cycle
from excavator_pin.errors import ExcavatorPinError
from excavator_pin.kinematics import bucket_pose
from excavator_pin.library import MotionLibrary
from excavator_pin.librarybuild import INDEX, LibraryError, build_library, read_index
from excavator_pin.libraryspec import (
    LibrarySpecError,
    Task,
    base_parameters,
    base_poses,
    load_spec,
    task_script,
)
from excavator_pin.model import load_model
from excavator_pin.recheck import RATIO_TOL
from excavator_pin.script import load_script

SPEC = """modes = ["min-time-direct"]
[grid]
dig_x = [7.0, 7.3, 7.6]
truck_swing = [1.3, 1.5708]
"""


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "excavator_pin", *args]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The library, built by the CLI, SIGKILLed after its first stored plan, and built again."""
    d = tmp_path_factory.mktemp("library")
    spec = d / "spec.toml"
    spec.write_text(SPEC)
    lib = d / "lib"
    cmd = _cli("library", "build", str(spec), "--out", str(lib), "--workers", "1", "--no-fit")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    index = lib / INDEX
    while time.monotonic() - t0 < 120:
        if index.is_file() and index.read_text().count("\n") >= 1:
            break
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    killed_mid_build = proc.poll() is None
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    lines_at_kill = index.read_text().count("\n") if index.is_file() else 0
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    return {"dir": d, "lib": lib, "spec": spec, "killed": killed_mid_build, "at_kill": lines_at_kill, "rerun": rerun}


@pytest.fixture(scope="module")
def library(built):
    lib = MotionLibrary.load(built["lib"])
    lib.fit()
    return lib


# -- spec and task scripts ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, match",
    [
        ('modes = ["min-time"]\ncolour = 1\n', "unknown keys"),
        ('modes = ["fast"]\n', "modes"),
        ("[grid]\ndig_width = [1.0]\n", r"\[grid\] unknown keys \['dig_width'\]"),
        ("[grid]\ntruck_swing = [90.0]\n", "looks like degrees"),
        ("[grid]\ndig_x = []\n", "non-empty list"),
        ("[grid]\ndig_x = [7.0, 7.0]\n", "repeated"),
        ('[grid]\nsoil = ["lome"]\n', "did you mean 'loam'"),
    ],
)
def test_spec_refuses_bad_input(tmp_path, text, match):
    p = tmp_path / "spec.toml"
    p.write_text(text)
    with pytest.raises(LibrarySpecError, match=match) as exc:
        load_spec(p)
    assert str(p) in str(exc.value)


@pytest.mark.parametrize("key, value", [("dig_x", 7000.0), ("truck_distance", 6100.0), ("dig_x", 11.0)])
def test_spec_refuses_lengths_beyond_the_reach(tmp_path, key, value):
    """mm given for m (or any length past the machine's reach) is refused before anything is planned."""
    from excavator_pin.kinematics import workspace

    p = tmp_path / "spec.toml"
    p.write_text(f'modes = ["min-time-direct"]\n[grid]\n{key} = [{value}]\n')
    with pytest.raises(LibrarySpecError, match=rf"\[grid\] {key} = {value:g}: expected m") as exc:
        build_library(load_spec(p), tmp_path / "lib")
    reach = workspace(load_model(None)).reach
    assert str(p) in str(exc.value) and f"{reach:.2f} m" in str(exc.value)
    assert ("looks like mm" in str(exc.value)) == (value > 100)
    assert not (tmp_path / "lib").exists()


def test_build_where_every_plan_fails_exits_1_without_a_cost(tmp_path):
    """Unreachable digs (within the reach figure, but not from the base's bucket angle): exit 1, FAILED."""
    spec = tmp_path / "spec.toml"
    spec.write_text('modes = ["min-time-direct"]\n[grid]\ndig_x = [10.3, 10.4]\n')
    lib = tmp_path / "lib"
    p = subprocess.run(
        _cli("library", "build", str(spec), "--out", str(lib), "--workers", "1"),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 1, p.stderr
    assert "FAILED: no plan of" in p.stderr and "(2 failed;" in p.stderr and "index.jsonl" in p.stderr
    assert "unreachable pose" in p.stderr  # the first failure's reason, not only in the index
    assert "10,000-plan" not in p.stdout and "no per-plan time or cost projection" in p.stdout
    rep = json.loads((lib / "build.json").read_text())
    assert rep["failed"] == 2 and rep["mean_plan_wall_s"] is None and rep["plans_per_s_per_worker"] == 0.0
    assert all(v is None for v in rep["cost_10000_plans_s"].values())  # (NaN is written as null)


def test_dig_depth_is_a_grade_the_planner_keeps(tmp_path):
    """dig_depth is the dig's max_dig_depth: a grade above the free optimum's depth binds (active, held on the
    re-check grid) and makes the dig longer; the free dig goes deeper than it."""
    from excavator_pin.planner import solve_min_time_direct
    from excavator_pin.spline import BoundaryConditions

    model = load_model(None)
    base = load_script(model)
    bp = base_parameters(model, base)
    out = {}
    for depth in (0.0, 0.5):  # 0: the placeholder of no grade
        text, _ = task_script(
            model, base, base_poses(model, base), Task("min-time-direct", 7.6, depth, 1.4, 6.0, "loam"), bp
        )
        p = tmp_path / f"s{depth}.toml"
        p.write_text(text)
        s = load_script(model, p)
        sp = s.phases[0]
        assert sp.limits.max_dig_depth == (depth or None)
        client = phase_client(model, "dig", s, sp.start, sp.end, limits=sp.limits)
        guess = np.vstack([sp.start, sp.via, sp.end])
        out[depth] = solve_min_time_direct(
            client, BoundaryConditions(sp.start, sp.end), sp.tf, options=s.options, guess=guess, phase="dig"
        )
    free, graded = out[0.0], out[0.5]
    assert "dig_depth" not in free.constraint_ratios
    assert "dig_depth" in graded.active_constraints and graded.constraint_ratios["dig_depth"] <= 1 + RATIO_TOL
    assert graded.tf > free.tf
    h = [
        float(base.terrain.section(np.array(bucket_pose(model, q).x), q[0])[0]) - bucket_pose(model, q).z
        for q in free.qa[::10]
    ]
    assert max(h) > 0.5  # the free dig's tip goes deeper than the grade


def test_task_script_edits_as_documented(tmp_path):
    """Each parameter edits the base script as the libraryspec docstring says (checked on the loaded qa)."""
    model = load_model(None)
    base = load_script(model)
    bp = base_parameters(model, base)
    assert bp["dig_x"] == pytest.approx(7.6) and bp["dig_via_depth"] == pytest.approx(0.6)
    assert bp["dig_depth"] is None and base.phases[0].limits.max_dig_depth is None  # no grade in the base
    task = Task("min-torque", 7.1, 0.9, 1.3, 6.2, "clay")
    text, files = task_script(model, base, base_poses(model, base), task, bp)
    assert files == {}
    p = tmp_path / "script.toml"
    p.write_text(text)
    s = load_script(model, p)
    pose = {sp.name: (bucket_pose(model, sp.start), bucket_pose(model, sp.end)) for sp in s.phases}
    base_pose = {sp.name: (bucket_pose(model, sp.start), bucket_pose(model, sp.end)) for sp in base.phases}
    assert pose["dig"][0].x == pytest.approx(7.1, abs=1e-6)
    assert pose["return"][1].x == pytest.approx(7.1, abs=1e-6)  # the base closes the cycle at the dig start
    assert pose["dig"][1].x == pytest.approx(base_pose["dig"][1].x, abs=1e-6)  # the dig's end is kept
    deepest = max(-bucket_pose(model, q).z for q in s.phases[0].via)  # flat ground at z = 0
    assert deepest == pytest.approx(0.9, abs=1e-6)
    # the grade: the dig's limit, and nowhere else
    assert s.phases[0].limits.max_dig_depth == 0.9
    assert all(sp.limits.max_dig_depth is None for sp in s.phases[1:])
    for name in ("lift", "dump"):
        assert pose[name][1].swing == pytest.approx(1.3, abs=1e-9)
        assert pose[name][1].x - base_pose[name][1].x == pytest.approx(0.2, abs=1e-6)
        assert pose[name][1].z == pytest.approx(base_pose[name][1].z, abs=1e-6)
    assert s.truck["swing"] == 1.3 and s.truck["distance"] == 6.2
    assert s.soil_source == "clay"
    assert [sp.tf for sp in s.phases] == [sp.tf for sp in base.phases]


# -- build: killed and resumed -----------------------------------------------------------------------------


def test_build_resumes_after_sigkill(built):
    assert built["killed"], "the build finished before it could be killed: the test did not test a kill"
    assert 1 <= built["at_kill"] < 6
    assert built["rerun"].returncode == 0, built["rerun"].stderr
    assert f"{built['at_kill']} already done" in built["rerun"].stdout
    lines = (built["lib"] / INDEX).read_text().splitlines()
    keys = [json.loads(line)["key"] for line in lines]
    assert len(keys) == 6 and len(set(keys)) == 6  # complete, no duplicates
    spec = load_spec(built["spec"])
    want = {
        Task("min-time-direct", x, 0.0, s, 6.0, "loam").key  # dig_depth 0: no grade
        for x in spec.grid["dig_x"]
        for s in spec.grid["truck_swing"]
    }
    assert set(keys) == want
    entries, dropped = read_index(built["lib"])
    assert dropped == 0
    for e in entries.values():
        r = CycleResult.load(built["lib"] / e["folder"])  # every entry loads
        assert r.success == e["success"] and r.duration == pytest.approx(e["duration_s"])
        assert (built["lib"] / e["folder"] / "script.toml").is_file()
        assert json.loads((built["lib"] / e["folder"] / "result.json").read_text())["script"] == "script.toml"
    folders = {p.name for p in (built["lib"] / "plans" / "min-time-direct").iterdir()}
    assert folders == {e["folder"].rsplit("/", 1)[-1] for e in entries.values()}  # no stray or staging folder


def test_torn_index_line_and_unindexed_folder_recovered(built, tmp_path):
    """A kill during the index write (torn line) or before it (folder committed, no entry) loses nothing."""
    import shutil

    lib = tmp_path / "lib"
    shutil.copytree(built["lib"], lib)
    text = (lib / INDEX).read_text()
    lines = text.splitlines(keepends=True)
    (lib / INDEX).write_text("".join(lines[:-1]) + lines[-1][:40])  # the last entry torn
    entries, dropped = read_index(lib)
    assert len(entries) == 5 and dropped == 1
    rep = build_library(load_spec(built["spec"]), lib, workers=1)  # nothing to plan: no cluster is started
    assert rep.recovered == 1 and rep.planned == 0 and rep.skipped == 6
    assert (lib / INDEX).read_text() == text  # rewritten whole, the same entries in the same order
    (lib / INDEX).write_text(text.replace(lines[2], '{"key": 1}\n'))
    with pytest.raises(LibraryError, match="line 3"):
        read_index(lib)


def test_build_refuses_another_model_or_folder(built, tmp_path):
    (tmp_path / "x.txt").write_text("mine")
    with pytest.raises(LibraryError, match="not a motion library"):
        build_library(load_spec(built["spec"]), tmp_path, workers=1)
    spec = tmp_path / "spec8.toml"
    models = Path(__file__).resolve().parents[1] / "models"
    spec.write_text(f'model = "{models / "excavator_8t"}"\n' + SPEC)
    with pytest.raises(LibraryError, match="choose another --out"):
        build_library(load_spec(spec), built["lib"], workers=1)


# -- the generator -----------------------------------------------------------------------------------------


def test_generator_reproduces_its_training_plans(library):
    ok = [e for e in library.entries.values() if e["success"]]
    assert len(ok) >= 5, [e["message"] for e in library.entries.values() if not e["success"]]
    for e in ok:
        p = e["params"]
        r = library.query(**{k: p[k] for k in ("dig_x", "dig_depth", "truck_swing", "truck_distance", "soil")})
        assert r.duration == pytest.approx(e["duration_s"], rel=1e-6)
        for ph, want in zip(r.phases, e["phases"]):
            assert np.allclose(ph.control_points, want["control_points"], atol=1e-6)
        # every planned phase held its limits on a grid the generated one's re-check grid is part of
        assert r.success, r.failure


def test_generated_ratios_are_what_they_say(library):
    """A query's efforts and ratios, recomputed from its samples by a fresh client, are the reported ones.

    Two tasks in turn: the second query's clients are the cached ones of the first with its own truck,
    payload and dump angles (MotionLibrary._client), and must evaluate like fresh ones."""
    for params in ({"dig_x": 7.3, "truck_swing": 1.4}, {"dig_x": 7.25, "truck_swing": 1.45}):
        r = library.query(**params)
        assert r.provenance["library"]["generated"] and r.provenance["library"]["query_time_s"] < 1.0
        script, _, _ = library._load_task_script(library._task(params, None))
        payload = 0.0
        for spec, ph in zip(script.phases, r.phases):
            client = phase_client(
                library.model, spec.name, script, spec.start, spec.end, payload=payload, limits=spec.limits
            )
            ev = client.evaluate(ph.qa, ph.qa_dot, ph.qa_ddot, False)
            assert np.allclose(ev.tau, ph.tau_a, rtol=1e-9, atol=1e-6)
            # the pressures and pump figures are the hydraulic model's the client used, and say which
            assert ph.hydraulics == client.hydraulics
            assert np.allclose(ph.p_head, ev.extra["p_head"]) and np.allclose(ph.flow, ev.extra["flow"])
            if client.hydraulics == "circuit":
                assert ph.work_mode == client.work_mode and ph.pump_pressure.shape == (len(ph.t), 2)
                assert np.allclose(ph.pump_pressure, ev.extra["pump_pressure"])
            worst = {}
            for c in ev.constraints:
                if c.ratio.size:
                    worst[c.name] = max(worst.get(c.name, -np.inf), float(np.max(c.ratio)))
            assert worst.keys() == ph.constraint_ratios.keys()
            for n, v in worst.items():
                assert ph.constraint_ratios[n] == pytest.approx(v, rel=1e-9, abs=1e-12)
            assert ph.success == all(v <= 1 + RATIO_TOL for v in worst.values())
            if spec.name == "dig":
                payload = min(ph.swept_volume, library.model.bucket.capacity) * script.soil.gamma
        assert np.allclose(r.phases[0].qa[0], script.phases[0].start) and np.allclose(
            r.phases[-1].qa[-1], script.phases[-1].end
        )


def test_generated_motion_that_breaks_a_limit_says_so(library, monkeypatch):
    g = library.fits[("min-time-direct", "loam")]
    real = g.predict

    def faster(p, ends):  # every phase 30 % shorter: faster than the optimum, so some limit must break
        return [(C, 0.7 * tf) for C, tf in real(p, ends)]

    monkeypatch.setattr(g, "predict", faster)
    r = library.query(dig_x=7.3, truck_swing=1.5708)
    assert not r.success
    bad = [p for p in r.phases if not p.success]
    assert bad and all("constraint violated" in p.message and "generated" in p.message for p in bad)
    assert all(max(p.constraint_ratios.values()) > 1 + RATIO_TOL for p in bad)


def test_query_outside_the_hull_is_refused(library):
    with pytest.raises(LibraryError, match="outside the hull"):
        library.query(dig_x=8.0, truck_swing=1.4)
    with pytest.raises(LibraryError, match="truck_distance = 6.1 m: the library has only truck_distance = 6"):
        library.query(dig_x=7.3, truck_swing=1.4, truck_distance=6.1)
    with pytest.raises(LibraryError, match="dig_depth = 0.8 m: the library has no grade") as exc:
        library.query(dig_x=7.3, truck_swing=1.4, dig_depth=0.8)
    assert "0 m" not in str(exc.value)
    with pytest.raises(LibraryError, match="soils are not interpolated"):
        library.query(dig_x=7.3, truck_swing=1.4, soil="clay")
    with pytest.raises(LibraryError, match="give a value"):
        library.query(truck_swing=1.4)
    r = library.query(dig_x=7.65, truck_swing=1.4, extrapolate=True)
    assert r.provenance["library"]["extrapolated"]


def _dense_check(library, script, phases):
    """An independent re-check of planned phases: each spline evaluated by the library's generator check on the
    planner's re-check grid of the grid it was optimised on (the samples of its own PhaseResult), with a fresh
    client of the task's script (payload chained from the dig)."""
    from excavator_pin.librarycheck import check_generated
    from excavator_pin.spline import SplineBasis

    opts, payload, out = script.options, 0.0, []
    for spec, p in zip(script.phases, phases):
        client = phase_client(library.model, spec.name, script, spec.start, spec.end, payload=payload)
        basis = SplineBasis(opts.control_points, opts.degree, np.linspace(0.0, 1.0, len(p.t)))
        out.append(check_generated(client, spec.name, p.mode, p.control_points, p.tf, opts, basis))
        if spec.name == "dig":
            payload = min(p.swept_volume, library.model.bucket.capacity) * script.soil.gamma
    return out


def test_polish_returns_only_verified_results(library):
    """Polished = the planner's verdict on a held-out task: a success holds every limit on its dense grid,
    within 1 % of a cold plan's duration, and starts on the nearest plans' grid."""
    task = {"dig_x": 7.3, "truck_swing": 1.45}
    gen = library.query(**task)
    pol = library.query(**task, polish=True)
    rec = pol.provenance["library"]
    assert rec["polished"] and not rec["generated"] and rec["generated_success"] == gen.success
    assert [s["phase"] for s in rec["solved"]] == [p.phase for p in pol.phases]
    assert all(s["solved"].startswith("min-time-direct from the library's motion") for s in rec["solved"])
    script, _, _ = library._load_task_script(library._task(task, None))
    cold = plan_cycle(library.model, script, "min-time-direct")
    assert cold.success and pol.success
    assert abs(pol.duration - cold.duration) <= 0.01 * cold.duration
    M0 = script.options.samples
    for p, c in zip(pol.phases, _dense_check(library, script, pol.phases)):
        assert "generated" not in p.message  # the planner's own message, not the generator's
        assert p.mode == "min-time-direct" and p.iterations > 0
        # re-checked on dense_factor x its optimisation grid, at least the planner's base re-check grid
        assert len(p.t) >= script.options.dense_factor * (M0 - 1) + 1
        assert all(v <= 1 + RATIO_TOL for v in p.constraint_ratios.values())
        assert c.success, c.message  # and so it is when checked again from its spline alone
        for k, v in p.constraint_ratios.items():
            assert c.constraint_ratios[k] == pytest.approx(v, rel=1e-6, abs=1e-9)


def test_polish_is_never_a_success_where_the_planner_fails(library, monkeypatch):
    """A task the cold planner cannot plan (here the dump's end pose breaks a clearance limit of 5 m, so the
    planner refuses it for any duration) is not a polished success: the phase is planned cold, and fails."""
    from dataclasses import replace

    task = {"dig_x": 7.3, "truck_swing": 1.45}
    real, real_fast = library._load_task_script, library._fast_task_script

    def limited(script):
        ph = list(script.phases)
        ph[2] = replace(ph[2], limits=replace(ph[2].limits, clearance=5.0))
        return replace(script, phases=tuple(ph))

    def impossible(t):
        script, text, files = real(t)
        return limited(script), text, files

    monkeypatch.setattr(library, "_load_task_script", impossible)  # the full script (a cold start's via poses)
    monkeypatch.setattr(library, "_fast_task_script", lambda t: limited(real_fast(t)))  # the query's and polish's
    cold = plan_cycle(library.model, impossible(library._task(task, None))[0], "min-time-direct")
    pol = library.query(**task, polish=True)
    assert not cold.phases[2].success
    assert not pol.success and not pol.phases[2].success
    assert pol.phases[2].message.startswith("planned cold (the polish failed")
    assert pol.provenance["library"]["solved"][2]["solved"].startswith("min-time-direct cold")


def _phase_problem(library, script, k, dig=None):
    """(client, boundary conditions, script tf) of phase k of a task script, the payload from the dig result."""
    from excavator_pin.cycle import phase_client
    from excavator_pin.soil import SoilModel
    from excavator_pin.spline import BoundaryConditions

    spec, model = script.phases[k], library.model
    payload = min(dig.swept_volume, model.bucket.capacity) * script.soil.gamma if k else 0.0
    sm = SoilModel.for_bucket(script.soil, script.terrain, model.bucket)
    client = phase_client(
        model, spec.name, script, spec.start, spec.end, payload=payload, soil_model=sm, limits=spec.limits
    )
    return client, BoundaryConditions(spec.start, spec.end), spec.tf


def _via_path(script, k):
    sp = script.phases[k]
    return np.vstack([sp.start, sp.via, sp.end]) if len(sp.via) else None


def test_polish_that_fails_is_planned_cold(library, monkeypatch):
    """A phase whose polish fails (here: made to fail) is planned cold as plan_cycle plans it, from the script's
    via poses (read from the full task script, only now), and says so."""
    import excavator_pin.librarypolish as lp

    real = lp.solve_min_time_direct

    def failing(client, bc, tf, *, options=None, guess=None, x0=None, **kw):
        r = real(client, bc, tf, options=options, guess=guess, x0=x0, **kw)
        if x0 is not None and kw.get("phase") == "dig":  # the polish (warm-started), not the cold plan
            r.success, r.message = False, "SLSQP did not converge: test"
        return r

    monkeypatch.setattr(lp, "solve_min_time_direct", failing)
    loads = []
    real_load = library._load_task_script
    monkeypatch.setattr(library, "_load_task_script", lambda t: loads.append(t) or real_load(t))
    r = library.query(dig_x=7.3, truck_swing=1.4, polish=True)
    dig = r.phases[0]
    assert r.success and "planned cold (the polish failed: SLSQP did not converge: test)" in dig.message
    assert r.provenance["library"]["solved"][0]["solved"].startswith("min-time-direct cold")
    assert len(loads) == 1  # the full script, once, for the cold start's via poses
    script = real_load(loads[0])[0]
    via = _via_path(script, 0)
    assert via is not None and len(via) > 2
    cold = real(*_phase_problem(library, script, 0), options=script.options, guess=via)
    assert dig.tf == pytest.approx(cold.tf, rel=1e-9) and dig.iterations > cold.iterations


def test_build_stores_each_plans_bfgs_matrices(library):
    """Every stored plan keeps, per phase, SLSQP's final BFGS matrix over the same variables (free control
    points and tf): one size per phase across the library, positive definite, listed in its index entry."""
    from excavator_pin.libraryindex import read_hessians
    from excavator_pin.sqp import unpack

    sizes = {}
    for e in library.entries.values():
        if not e["success"]:
            continue
        mats = read_hessians(library.folder / e["folder"])
        for ph in e["phases"]:
            n = np.asarray(ph["control_points"])[3:-3].size + 1
            assert ph["hessians"] == ["min-time-direct"]
            h = mats[(ph["phase"], "min-time-direct")]
            assert len(h) == n * (n + 1) // 2
            sizes.setdefault(ph["phase"], set()).add(len(h))
            assert np.all(np.linalg.eigvalsh(unpack(h, n)) > 0)
    assert sizes and all(len(v) == 1 for v in sizes.values())


def test_polish_starts_from_the_nearest_plans_matrix(library, monkeypatch):
    """A polish's start carries the nearest plan's matrix per phase (the mean of k with k_hessian = k; none for
    the phases of HESSIAN_SKIP), and the polish from it says so and returns the planner's verified result."""
    import excavator_pin.librarypolish as lp
    from excavator_pin.sqp import pack, unpack

    task = {"dig_x": 7.3, "truck_swing": 1.45}
    t = library._task(task, None)
    g, p = library._group(t, False)
    script = library._load_task_script(t)[0]
    ends = [(s.start, s.end) for s in script.phases]
    gen = library.query(**task)
    default = library._starts(g, p, ends, gen)
    assert [not d.hessians for d in default] == [s.name in lp.HESSIAN_SKIP for s in script.phases]
    monkeypatch.setattr(lp, "HESSIAN_SKIP", ())
    near = g.nearest(p, 3)
    mats = [library._matrices(g.keys[int(i)]) for i in near]
    one = library._starts(g, p, ends, gen)
    three = lp.polish_starts(g, p, ends, gen, library.entries, 3, matrices=library._matrices, k_hessian=3)
    none = lp.polish_starts(g, p, ends, gen, library.entries, 3)
    for j, spec in enumerate(script.phases):
        key = (spec.name, "min-time-direct")
        assert np.array_equal(one[j].hessians["min-time-direct"], mats[0][key])
        n = np.asarray(gen.phases[j].control_points)[3:-3].size + 1
        mean = sum(unpack(m[key], n) for m in mats) / 3
        assert np.allclose(unpack(three[j].hessians["min-time-direct"], n), mean, rtol=1e-10, atol=1e-12)
        assert np.allclose(three[j].hessians["min-time-direct"], pack(mean))
        assert none[j].hessians == {}
    pol = library.query(**task, polish=True)
    assert pol.success
    assert all(
        "SLSQP started from the nearest plans' BFGS matrix" in s["solved"] for s in pol.provenance["library"]["solved"]
    )
    cold = plan_cycle(library.model, script, "min-time-direct")
    assert abs(pol.duration - cold.duration) <= 0.01 * cold.duration
    for c in _dense_check(library, script, pol.phases):
        assert c.success, c.message  # verified again from its spline alone


def test_library_without_matrices_still_loads_and_polishes(built, tmp_path):
    """A library built before the matrices were stored (no hessians.npz, no "hessians" in its index) loads,
    fits and polishes from the identity, exactly as a polish told to use no matrix."""
    import shutil

    import excavator_pin.librarypolish as lp

    old = tmp_path / "old"
    shutil.copytree(built["lib"], old)
    for f in old.rglob("hessians.npz"):
        f.unlink()
    lines = []
    for line in (old / INDEX).read_text().splitlines():
        e = json.loads(line)
        for ph in e.get("phases") or []:
            ph.pop("hessians", None)
        lines.append(json.dumps(e))
    (old / INDEX).write_text("\n".join(lines) + "\n")
    for f in old.rglob("entry.json"):
        e = json.loads(f.read_text())
        for ph in e.get("phases") or []:
            ph.pop("hessians", None)
        f.write_text(json.dumps(e))
    lib = MotionLibrary.load(old)
    lib.fit()
    task = {"dig_x": 7.3, "truck_swing": 1.45}
    pol = lib.query(**task, polish=True)
    assert pol.success and all("BFGS" not in s["solved"] for s in pol.provenance["library"]["solved"])
    assert all(lib._matrices(k) == {} for k in lib.entries)
    k, lp.HESSIAN_NEIGHBOURS = lp.HESSIAN_NEIGHBOURS, 0
    try:
        ident = MotionLibrary.load(built["lib"])
        ident.fit()
        same = ident.query(**task, polish=True)
    finally:
        lp.HESSIAN_NEIGHBOURS = k
    assert same.duration == pol.duration
    assert [p.iterations for p in same.phases] == [p.iterations for p in pol.phases]


def test_min_time_polish_says_what_it_solved(library):
    """min-time: the polish is the direct formulation's, labelled min-time-direct (line search not run);
    search=True runs min-time's line search below it, never longer."""
    from excavator_pin.librarypolish import polish_cycle

    task = library._task({"dig_x": 7.3, "truck_swing": 1.45}, None)
    g, p = library._group(task, False)
    script = library._load_task_script(task)[0]
    ends = [(s.start, s.end) for s in script.phases]
    gen = library._recheck(task, library._fast_task_script(task), g.predict(p, ends))
    starts = library._starts(g, p, ends, gen)
    quick = polish_cycle(library.model, script, "min-time", starts)
    assert quick.mode == "min-time-direct" and quick.success
    for ph, s in zip(quick.phases, quick._polish):
        assert ph.mode == "min-time-direct" and "line search below it not run" in ph.message
        assert "line search not run" in s["solved"]
    full = polish_cycle(library.model, script, "min-time", starts[:1] + starts[1:], search=True)
    assert full.mode == "min-time" and full.success
    for a, b in zip(quick.phases, full.phases):
        assert b.mode == "min-time" and b.tf <= a.tf * (1 + 1e-9)


def test_min_time_polish_starts_from_the_direct_plans_where_the_library_has_them(library, monkeypatch):
    """A min-time polish (the direct formulation) starts from the min-time-direct group's generated motion, grids
    and matrices when that group covers the task, keeping the min-time plans' shapes for the shorter-duration
    check; without it, or outside its hull, from the min-time group's own."""
    import dataclasses

    from excavator_pin.libraryfit import PhaseFit

    d = library.fits[("min-time-direct", "loam")]
    # a stand-in min-time group: the same plans with every phase's mean feature shifted (other motions)
    shifted = {n: PhaseFit(f.mean + 1e-3, f.axes, f.params, f.coeffs, f.explained) for n, f in d.phases.items()}
    mt = dataclasses.replace(d, mode="min-time", phases=shifted)
    monkeypatch.setitem(library.fits, ("min-time", "loam"), mt)
    task = dataclasses.replace(library._task({"dig_x": 7.3, "truck_swing": 1.45}, None), mode="min-time")
    p = np.array([getattr(task, a) for a in mt.axes])
    script = library._fast_task_script(task)
    ends = [(s.start, s.end) for s in script.phases]
    gen = library._recheck(task, script, mt.predict(p, ends))
    starts, start_mode = library._polish_starts(task, mt, p, ends, gen)
    assert start_mode == "min-time-direct"
    own = library._starts(mt, p, ends, gen)
    for s, (C, tf), o, ph in zip(starts, d.predict(p, ends), own, gen.phases):
        assert np.array_equal(s.control_points, C) and s.tf == tf
        assert not np.allclose(s.control_points, ph.control_points)  # not the min-time group's motion
        assert s.source == "the library's min-time-direct motion"
        assert all(np.array_equal(a[0], b[0]) for a, b in zip(s.neighbours, o.neighbours))
    # outside the direct group's hull (or without it): the min-time group's own start
    monkeypatch.setattr(type(d), "contains", lambda self, x, tol=1e-9: self is not d)
    starts, start_mode = library._polish_starts(task, mt, p, ends, gen)
    assert start_mode == "min-time" and all(s.source is None for s in starts)
    for s, ph in zip(starts, gen.phases):
        assert np.array_equal(s.control_points, ph.control_points)


def test_query_recheck_is_the_planners(library):
    """The query's check (check_generated) of a planned phase on the planner's own re-check grid (dense_factor
    times the grid it optimised on, refined or not) gives the planner's ratios and verdict."""
    from excavator_pin.librarycheck import check_generated
    from excavator_pin.planner import solve_min_time_direct
    from excavator_pin.spline import BoundaryConditions, SplineBasis

    script = library.script
    spec = script.phases[1]  # the lift: refined to 61 samples with the default script
    client = phase_client(library.model, spec.name, script, spec.start, spec.end, payload=1500.0)
    r = solve_min_time_direct(client, BoundaryConditions(spec.start, spec.end), spec.tf, options=script.options)
    assert r.success and len(r.t) > script.options.dense_factor * (script.options.samples - 1) + 1  # refined
    basis = SplineBasis(script.options.control_points, script.options.degree, np.linspace(0.0, 1.0, len(r.t)))
    c = check_generated(client, spec.name, r.mode, r.control_points, r.tf, script.options, basis)
    assert c.success == r.success and np.allclose(c.t, r.t)
    assert c.constraint_ratios.keys() == r.constraint_ratios.keys()
    for k, v in r.constraint_ratios.items():
        assert c.constraint_ratios[k] == pytest.approx(v, rel=1e-9, abs=1e-12)
    assert c.objective == pytest.approx(r.objective, rel=1e-9)


def test_dense_query_checks_on_the_grid_the_plans_needed(library):
    """dense=True re-checks each phase on the planner's re-check grid of the finest grid its nearest training
    plans ended on (the default: the base re-check grid); the motion itself is the same."""
    task = {"dig_x": 7.3, "truck_swing": 1.45}
    base = library.query(**task)
    dense = library.query(**task, dense=True)
    t = library._task(task, None)
    g, p = library._group(t, False)
    near = g.nearest(p, 3)
    opts = library.script.options
    for k, (a, b) in enumerate(zip(base.phases, dense.phases)):
        M = max([library.entries[g.keys[int(i)]]["phases"][k]["samples"] for i in near] + [opts.samples])
        assert len(a.t) == opts.dense_factor * (opts.samples - 1) + 1
        assert len(b.t) == opts.dense_factor * (M - 1) + 1
        assert np.array_equal(a.control_points, b.control_points) and a.tf == b.tf
        for r, x in ((base, a), (dense, b)):  # the record says on how many samples each phase was re-checked
            assert r.provenance["library"]["recheck_samples"][x.phase] == len(x.t)
        assert dense.provenance["library"]["dense"] and not base.provenance["library"]["dense"]
        for name, v in a.constraint_ratios.items():  # the base grid's samples are a subset of the dense grid's
            if (len(b.t) - 1) % (len(a.t) - 1) == 0 and name != "soil_volume":  # (a path integral: not per sample)
                assert b.constraint_ratios[name] >= v - 1e-12, name


def test_joint_interpolator_predicts_each_phase(library):
    """One interpolator of all phases' PCA coefficients gives what each phase's own interpolator gives."""
    from excavator_pin.libraryfit import greville, reconstruct

    g = library.fits[("min-time-direct", "loam")]
    script = library.script
    ends = [(s.start, s.end) for s in script.phases]
    for p in ([7.1, 1.35], [7.45, 1.52]):
        joint = g.predict(np.array(p), ends)
        x = g.normalise(np.array(p))
        for (C, tf), f, (q0, q1) in zip(joint, g.phases.values(), ends):
            C1, tf1 = reconstruct(f.predict(x), q0, q1, greville(g.n, g.degree), g.span, g.n)
            assert np.allclose(C, C1, rtol=1e-9, atol=1e-12) and tf == pytest.approx(tf1, rel=1e-12)


# -- the query command -------------------------------------------------------------------------------------


def test_cli_query_writes_a_plan_folder_with_its_script(built, library, tmp_path):
    out = tmp_path / "q"
    p = subprocess.run(
        _cli(
            "library",
            "query",
            str(built["lib"]),
            "--dig-x",
            "7.3",
            "--truck-swing",
            "1.5708",
            "--out",
            str(out),
            "--no-figures",
        ),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    opts = library.script.options
    assert f"with the {opts.dense_factor * (opts.samples - 1) + 1}-sample re-check (the first" in p.stdout, p.stdout
    r = CycleResult.load(out)
    assert r.success and r.provenance["library"]["task"]["dig_x"] == 7.3
    summary = json.loads((out / "result.json").read_text())
    assert summary["script"] == "script.toml"
    s = load_script(library.model, out / summary["script"])  # the same task can be planned cold from it
    assert bucket_pose(library.model, s.phases[0].start).x == pytest.approx(7.3, abs=1e-6)
    # the task's script is recorded with its SHA-256, so an edited script.toml is told apart (simulate)
    from excavator_pin.errors import ExcavatorPinError
    from excavator_pin.provenance import file_sha256
    from excavator_pin.simplan import plan_script

    assert r.provenance["script"]["sha256"] == file_sha256(out / "script.toml")
    assert plan_script(library.model, r, out).path is not None
    (out / "script.toml").write_text((out / "script.toml").read_text() + "\n# edited\n")
    with pytest.raises(ExcavatorPinError, match="script"):
        plan_script(library.model, r, out)
    bad = subprocess.run(
        _cli(
            "library", "query", str(built["lib"]), "--dig-x", "9", "--truck-swing", "1.4", "--out", str(tmp_path / "r")
        ),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "outside the hull" in bad.stderr and not (tmp_path / "r").exists()


def test_retime_slows_a_breaking_phase_down_until_it_holds(library, monkeypatch):
    g = library.fits[("min-time-direct", "loam")]
    real = g.predict
    monkeypatch.setattr(g, "predict", lambda p, ends: [(C, 0.97 * tf) for C, tf in real(p, ends)])
    raw = library.query(dig_x=7.3, truck_swing=1.5708)
    fixed = library.query(dig_x=7.3, truck_swing=1.5708, retime=True)
    assert not raw.success and fixed.success
    factors = fixed.provenance["library"]["retimed"]
    assert factors  # the phases that broke a limit, with their factors
    for a, b in zip(raw.phases, fixed.phases):
        if a.success:
            assert b.tf == a.tf  # a phase that held is left as it was
        else:
            k = factors[a.phase]
            assert 1.0 < k <= 1.25 and b.tf == pytest.approx(k * a.tf) and "slowed down" in b.message
            assert np.allclose(a.control_points, b.control_points)  # the same path
            assert all(v <= 1 + RATIO_TOL for v in b.constraint_ratios.values())
            # and k is the smallest such factor, to 0.1 %: 0.2 % less breaks a limit again
            i = [p.phase for p in raw.phases].index(a.phase)
            less = 0.97 * k * (1 - 2e-3)
            monkeypatch.setattr(
                g,
                "predict",
                lambda p, ends, i=i, f=less: [
                    (C, (f if j == i else 0.97) * tf) for j, (C, tf) in enumerate(real(p, ends))
                ],
            )
            assert not library.query(dig_x=7.3, truck_swing=1.5708).phases[i].success


@pytest.mark.parametrize(
    "params",
    [
        {"dig_x": 7.3, "truck_swing": 1.4},
        {"dig_x": 7.05, "truck_swing": 1.31, "dig_depth": 0.9, "truck_distance": 6.2},
        {"dig_x": 7.6, "truck_swing": -2.9, "soil": "clay"},
    ],
)
def test_fast_task_script_is_what_load_script_gives(library, params):
    """The query's in-memory task script equals load_script of the task's TOML (poses, truck, soil, limits)."""
    task = library._task(params, None)
    fast = library._fast_task_script(task)
    slow = library._load_task_script(task)[0]
    for a, b in zip(fast.phases, slow.phases):
        assert a.name == b.name and a.tf == b.tf and a.limits == b.limits
        assert np.allclose(a.start, b.start, atol=1e-9) and np.allclose(a.end, b.end, atol=1e-9)
    assert fast.truck == slow.truck and fast.soil == slow.soil and fast.options == slow.options
    assert fast.limits == slow.limits and fast.terrain.to_dict() == slow.terrain.to_dict()


def test_fast_task_script_refuses_what_load_script_refuses(library):
    far = library._task({"dig_x": 7.3, "truck_swing": 1.4, "truck_distance": 7.5}, None)
    with pytest.raises(LibraryError, match="unreachable pose"):
        library._fast_task_script(far)
    with pytest.raises(ExcavatorPinError, match="unreachable pose"):
        library._load_task_script(far)
    near = library._task({"dig_x": 7.3, "truck_swing": 1.4, "truck_distance": 2.0}, None)
    with pytest.raises(ExcavatorPinError):
        library._load_task_script(near)
    with pytest.raises(LibraryError, match=r"\[truck\]|unreachable"):
        library._fast_task_script(near)


def test_no_grade_is_none_not_0_and_old_indexes_still_read(built, library):
    """A library without a grade shows dig_depth null / none (0.0 is only the key's placeholder)."""
    entries, _ = read_index(built["lib"])
    assert entries and all(e["params"]["dig_depth"] is None for e in entries.values())
    e = next(iter(entries.values()))
    assert "dig_depth = none" in (built["lib"] / e["folder"] / "script.toml").read_text()
    r = library.query(dig_x=7.3, truck_swing=1.4)
    assert r.provenance["library"]["task"]["dig_depth"] is None
    fit = json.loads((built["lib"] / "fit" / "fit.json").read_text())
    assert all(g["fixed"]["dig_depth"] is None for g in fit["groups"])
    old = {**e, "params": {**e["params"], "dig_depth": 0.0}}  # an index written before: the same task and key
    assert Task.from_entry(old) == Task.from_entry(e) and Task.from_entry(old).key == e["key"]


def test_query_and_polish_run_with_the_planners_blas_threads(library, monkeypatch):
    """A query (and its polish) runs with ``[options] blas_threads`` BLAS threads (1 by default) from start to end,
    the re-check between the solves included, and gives the process its own setting back afterwards."""
    from threadpoolctl import threadpool_info

    import excavator_pin.library as lib_mod
    import excavator_pin.librarypolish as polish_mod

    def blas():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    seen: list[int] = []

    def watch(fn):
        def wrapped(*a, **kw):
            seen.append(max(blas()))
            return fn(*a, **kw)

        return wrapped

    monkeypatch.setattr(lib_mod, "check_generated", watch(lib_mod.check_generated))  # the query's re-check
    monkeypatch.setattr(polish_mod, "cycle_energy", watch(polish_mod.cycle_energy))  # after the polish's last solve
    before = blas()
    loads = []
    real_load = library._load_task_script
    monkeypatch.setattr(library, "_load_task_script", lambda t: loads.append(t) or real_load(t))
    library.query(dig_x=7.3, truck_swing=1.45, polish=True)
    assert loads == []  # a polish that needs no cold start never reads the full script
    assert len(seen) == 5 and set(seen) == {library.script.options.blas_threads} == {1}
    assert blas() == before
