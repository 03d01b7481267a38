"""The motion library: spec and task scripts, a build killed with SIGKILL and resumed, the generator, the query.

One small library (3 x 2 tasks, min-time-direct, one worker) is built by the command line once per session
(the ``library_built`` and ``motion_library`` fixtures of conftest.py, shared with test_librarypolish.py),
killed with SIGKILL after its first stored plan and run again; the other tests use it.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import LIBRARY_SPEC, cli_command

from excavator_pin.cycle import CycleResult, phase_client
from excavator_pin.errors import ExcavatorPinError
from excavator_pin.kinematics import bucket_pose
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
        cli_command("library", "build", str(spec), "--out", str(lib), "--workers", "1"),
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


def test_build_resumes_after_sigkill(library_built):
    assert library_built["killed"], "the build finished before it could be killed: the test did not test a kill"
    assert 1 <= library_built["at_kill"] < 6
    assert library_built["rerun"].returncode == 0, library_built["rerun"].stderr
    assert f"{library_built['at_kill']} already done" in library_built["rerun"].stdout
    lines = (library_built["lib"] / INDEX).read_text().splitlines()
    keys = [json.loads(line)["key"] for line in lines]
    assert len(keys) == 6 and len(set(keys)) == 6  # complete, no duplicates
    spec = load_spec(library_built["spec"])
    want = {
        Task("min-time-direct", x, 0.0, s, 6.0, "loam").key  # dig_depth 0: no grade
        for x in spec.grid["dig_x"]
        for s in spec.grid["truck_swing"]
    }
    assert set(keys) == want
    entries, dropped = read_index(library_built["lib"])
    assert dropped == 0
    for e in entries.values():
        r = CycleResult.load(library_built["lib"] / e["folder"])  # every entry loads
        assert r.success == e["success"] and r.duration == pytest.approx(e["duration_s"])
        assert (library_built["lib"] / e["folder"] / "script.toml").is_file()
        assert json.loads((library_built["lib"] / e["folder"] / "result.json").read_text())["script"] == "script.toml"
    folders = {p.name for p in (library_built["lib"] / "plans" / "min-time-direct").iterdir()}
    assert folders == {e["folder"].rsplit("/", 1)[-1] for e in entries.values()}  # no stray or staging folder


def test_torn_index_line_and_unindexed_folder_recovered(library_built, tmp_path):
    """A kill during the index write (torn line) or before it (folder committed, no entry) loses nothing."""
    import shutil

    lib = tmp_path / "lib"
    shutil.copytree(library_built["lib"], lib)
    text = (lib / INDEX).read_text()
    lines = text.splitlines(keepends=True)
    (lib / INDEX).write_text("".join(lines[:-1]) + lines[-1][:40])  # the last entry torn
    entries, dropped = read_index(lib)
    assert len(entries) == 5 and dropped == 1
    rep = build_library(load_spec(library_built["spec"]), lib, workers=1)  # nothing to plan: no cluster is started
    assert rep.recovered == 1 and rep.planned == 0 and rep.skipped == 6
    assert (lib / INDEX).read_text() == text  # rewritten whole, the same entries in the same order
    (lib / INDEX).write_text(text.replace(lines[2], '{"key": 1}\n'))
    with pytest.raises(LibraryError, match="line 3"):
        read_index(lib)


def test_build_refuses_another_model_or_folder(library_built, tmp_path):
    (tmp_path / "x.txt").write_text("mine")
    with pytest.raises(LibraryError, match="not a motion library"):
        build_library(load_spec(library_built["spec"]), tmp_path, workers=1)
    spec = tmp_path / "spec8.toml"
    models = Path(__file__).resolve().parents[1] / "models"
    spec.write_text(f'model = "{models / "excavator_8t"}"\n' + LIBRARY_SPEC)
    with pytest.raises(LibraryError, match="choose another --out"):
        build_library(load_spec(spec), library_built["lib"], workers=1)


# -- the generator -----------------------------------------------------------------------------------------


def test_generator_reproduces_its_training_plans(motion_library):
    ok = [e for e in motion_library.entries.values() if e["success"]]
    assert len(ok) >= 5, [e["message"] for e in motion_library.entries.values() if not e["success"]]
    for e in ok:
        p = e["params"]
        r = motion_library.query(**{k: p[k] for k in ("dig_x", "dig_depth", "truck_swing", "truck_distance", "soil")})
        assert r.duration == pytest.approx(e["duration_s"], rel=1e-6)
        for ph, want in zip(r.phases, e["phases"]):
            assert np.allclose(ph.control_points, want["control_points"], atol=1e-6)
        # every planned phase held its limits on a grid the generated one's re-check grid is part of
        assert r.success, r.failure


def test_generated_ratios_are_what_they_say(motion_library):
    """A query's efforts and ratios, recomputed from its samples by a fresh client, are the reported ones.

    Two tasks in turn: the second query's clients are the cached ones of the first with its own truck,
    payload and dump angles (MotionLibrary._client), and must evaluate like fresh ones."""
    for params in ({"dig_x": 7.3, "truck_swing": 1.4}, {"dig_x": 7.25, "truck_swing": 1.45}):
        r = motion_library.query(**params)
        assert r.provenance["library"]["generated"] and r.provenance["library"]["query_time_s"] < 1.0
        script, _, _ = motion_library._load_task_script(motion_library._task(params, None))
        payload = 0.0
        for spec, ph in zip(script.phases, r.phases):
            client = phase_client(
                motion_library.model, spec.name, script, spec.start, spec.end, payload=payload, limits=spec.limits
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
                payload = min(ph.swept_volume, motion_library.model.bucket.capacity) * script.soil.gamma
        assert np.allclose(r.phases[0].qa[0], script.phases[0].start) and np.allclose(
            r.phases[-1].qa[-1], script.phases[-1].end
        )


def test_generated_motion_that_breaks_a_limit_says_so(motion_library, monkeypatch):
    g = motion_library.fits[("min-time-direct", "loam")]
    real = g.predict

    def faster(p, ends):  # every phase 30 % shorter: faster than the optimum, so some limit must break
        return [(C, 0.7 * tf) for C, tf in real(p, ends)]

    monkeypatch.setattr(g, "predict", faster)
    r = motion_library.query(dig_x=7.3, truck_swing=1.5708)
    assert not r.success
    bad = [p for p in r.phases if not p.success]
    assert bad and all("constraint violated" in p.message and "generated" in p.message for p in bad)
    assert all(max(p.constraint_ratios.values()) > 1 + RATIO_TOL for p in bad)


def test_query_outside_the_hull_is_refused(motion_library):
    with pytest.raises(LibraryError, match="outside the hull"):
        motion_library.query(dig_x=8.0, truck_swing=1.4)
    with pytest.raises(LibraryError, match="truck_distance = 6.1 m: the library has only truck_distance = 6"):
        motion_library.query(dig_x=7.3, truck_swing=1.4, truck_distance=6.1)
    with pytest.raises(LibraryError, match="dig_depth = 0.8 m: the library has no grade") as exc:
        motion_library.query(dig_x=7.3, truck_swing=1.4, dig_depth=0.8)
    assert "0 m" not in str(exc.value)
    with pytest.raises(LibraryError, match="soils are not interpolated"):
        motion_library.query(dig_x=7.3, truck_swing=1.4, soil="clay")
    with pytest.raises(LibraryError, match="give a value"):
        motion_library.query(truck_swing=1.4)
    r = motion_library.query(dig_x=7.65, truck_swing=1.4, extrapolate=True)
    assert r.provenance["library"]["extrapolated"]
    # the Python API names mm and degrees as the CLI does, extrapolate or not (not "outside the hull")
    with pytest.raises(LibraryError, match="looks like degrees"):
        motion_library.query(dig_x=7.3, truck_swing=80.0, extrapolate=True)
    with pytest.raises(LibraryError, match="dig_x = 7300.*mm"):
        motion_library.query(dig_x=7300.0, truck_swing=1.4)
    # a value next to the library's one is told apart from it
    with pytest.raises(LibraryError, match="truck_distance = 6.0000001 m: the library has only truck_distance = 6 m"):
        motion_library.query(dig_x=7.3, truck_swing=1.4, truck_distance=6.0000001)


def test_query_recheck_is_the_planners(motion_library):
    """The query's check (check_generated) of a planned phase on the planner's own re-check grid (dense_factor
    times the grid it optimised on, refined or not) gives the planner's ratios and verdict."""
    from excavator_pin.librarycheck import check_generated
    from excavator_pin.planner import solve_min_time_direct
    from excavator_pin.spline import BoundaryConditions, SplineBasis

    script = motion_library.script
    spec = script.phases[1]  # the lift: refined to 61 samples with the default script
    client = phase_client(motion_library.model, spec.name, script, spec.start, spec.end, payload=1500.0)
    r = solve_min_time_direct(client, BoundaryConditions(spec.start, spec.end), spec.tf, options=script.options)
    assert r.success and len(r.t) > script.options.dense_factor * (script.options.samples - 1) + 1  # refined
    basis = SplineBasis(script.options.control_points, script.options.degree, np.linspace(0.0, 1.0, len(r.t)))
    c = check_generated(client, spec.name, r.mode, r.control_points, r.tf, script.options, basis)
    assert c.success == r.success and np.allclose(c.t, r.t)
    assert c.constraint_ratios.keys() == r.constraint_ratios.keys()
    for k, v in r.constraint_ratios.items():
        assert c.constraint_ratios[k] == pytest.approx(v, rel=1e-9, abs=1e-12)
    assert c.objective == pytest.approx(r.objective, rel=1e-9)


def test_dense_query_checks_on_the_grid_the_plans_needed(motion_library):
    """dense=True re-checks each phase on the planner's re-check grid of the finest grid its nearest training
    plans ended on (the default: the base re-check grid); the motion itself is the same."""
    task = {"dig_x": 7.3, "truck_swing": 1.45}
    base = motion_library.query(**task)
    dense = motion_library.query(**task, dense=True)
    t = motion_library._task(task, None)
    g, p = motion_library._group(t, False)
    near = g.nearest(p, 3)
    opts = motion_library.script.options
    for k, (a, b) in enumerate(zip(base.phases, dense.phases)):
        M = max([motion_library.entries[g.keys[int(i)]]["phases"][k]["samples"] for i in near] + [opts.samples])
        assert len(a.t) == opts.dense_factor * (opts.samples - 1) + 1
        assert len(b.t) == opts.dense_factor * (M - 1) + 1
        assert np.array_equal(a.control_points, b.control_points) and a.tf == b.tf
        for r, x in ((base, a), (dense, b)):  # the record says on how many samples each phase was re-checked
            assert r.provenance["library"]["recheck_samples"][x.phase] == len(x.t)
        assert dense.provenance["library"]["dense"] and not base.provenance["library"]["dense"]
        for name, v in a.constraint_ratios.items():  # the base grid's samples are a subset of the dense grid's
            if (len(b.t) - 1) % (len(a.t) - 1) == 0 and name != "soil_volume":  # (a path integral: not per sample)
                assert b.constraint_ratios[name] >= v - 1e-12, name


def test_joint_interpolator_predicts_each_phase(motion_library):
    """One interpolator of all phases' PCA coefficients gives what each phase's own interpolator gives."""
    from excavator_pin.libraryfit import greville, reconstruct

    g = motion_library.fits[("min-time-direct", "loam")]
    script = motion_library.script
    ends = [(s.start, s.end) for s in script.phases]
    for p in ([7.1, 1.35], [7.45, 1.52]):
        joint = g.predict(np.array(p), ends)
        x = g.normalise(np.array(p))
        for (C, tf), f, (q0, q1) in zip(joint, g.phases.values(), ends):
            C1, tf1 = reconstruct(f.predict(x), q0, q1, greville(g.n, g.degree), g.span, g.n)
            assert np.allclose(C, C1, rtol=1e-9, atol=1e-12) and tf == pytest.approx(tf1, rel=1e-12)


# -- the query command -------------------------------------------------------------------------------------


def test_cli_query_writes_a_plan_folder_with_its_script(library_built, motion_library, tmp_path):
    out = tmp_path / "q"
    p = subprocess.run(
        cli_command(
            "library",
            "query",
            str(library_built["lib"]),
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
    opts = motion_library.script.options
    assert f"with the {opts.dense_factor * (opts.samples - 1) + 1}-sample re-check (the first" in p.stdout, p.stdout
    r = CycleResult.load(out)
    assert r.success and r.provenance["library"]["task"]["dig_x"] == 7.3
    summary = json.loads((out / "result.json").read_text())
    assert summary["script"] == "script.toml"
    s = load_script(motion_library.model, out / summary["script"])  # the same task can be planned cold from it
    assert bucket_pose(motion_library.model, s.phases[0].start).x == pytest.approx(7.3, abs=1e-6)
    # the task's script is recorded with its SHA-256, so an edited script.toml is told apart (simulate)
    from excavator_pin.errors import ExcavatorPinError
    from excavator_pin.provenance import file_sha256
    from excavator_pin.simplan import plan_script

    assert r.provenance["script"]["sha256"] == file_sha256(out / "script.toml")
    assert plan_script(motion_library.model, r, out).path is not None
    (out / "script.toml").write_text((out / "script.toml").read_text() + "\n# edited\n")
    with pytest.raises(ExcavatorPinError, match="script"):
        plan_script(motion_library.model, r, out)
    bad = subprocess.run(
        cli_command(
            "library",
            "query",
            str(library_built["lib"]),
            "--dig-x",
            "9",
            "--truck-swing",
            "1.4",
            "--out",
            str(tmp_path / "r"),
        ),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "outside the hull" in bad.stderr and not (tmp_path / "r").exists()


def test_retime_slows_a_breaking_phase_down_until_it_holds(motion_library, monkeypatch):
    g = motion_library.fits[("min-time-direct", "loam")]
    real = g.predict
    monkeypatch.setattr(g, "predict", lambda p, ends: [(C, 0.97 * tf) for C, tf in real(p, ends)])
    raw = motion_library.query(dig_x=7.3, truck_swing=1.5708)
    fixed = motion_library.query(dig_x=7.3, truck_swing=1.5708, retime=True)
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
            assert not motion_library.query(dig_x=7.3, truck_swing=1.5708).phases[i].success


@pytest.mark.parametrize(
    "params",
    [
        {"dig_x": 7.3, "truck_swing": 1.4},
        {"dig_x": 7.05, "truck_swing": 1.31, "dig_depth": 0.9, "truck_distance": 6.2},
        {"dig_x": 7.6, "truck_swing": -2.9, "soil": "clay"},
    ],
)
def test_fast_task_script_is_what_load_script_gives(motion_library, params):
    """The query's in-memory task script equals load_script of the task's TOML (poses, truck, soil, limits)."""
    task = motion_library._task(params, None)
    fast = motion_library._fast_task_script(task)
    slow = motion_library._load_task_script(task)[0]
    for a, b in zip(fast.phases, slow.phases):
        assert a.name == b.name and a.tf == b.tf and a.limits == b.limits
        assert np.allclose(a.start, b.start, atol=1e-9) and np.allclose(a.end, b.end, atol=1e-9)
    assert fast.truck == slow.truck and fast.soil == slow.soil and fast.options == slow.options
    assert fast.limits == slow.limits and fast.terrain.to_dict() == slow.terrain.to_dict()


def test_fast_task_script_refuses_what_load_script_refuses(motion_library):
    far = motion_library._task({"dig_x": 7.3, "truck_swing": 1.4, "truck_distance": 7.5}, None)
    with pytest.raises(LibraryError, match="unreachable pose"):
        motion_library._fast_task_script(far)
    with pytest.raises(ExcavatorPinError, match="unreachable pose"):
        motion_library._load_task_script(far)
    near = motion_library._task({"dig_x": 7.3, "truck_swing": 1.4, "truck_distance": 2.0}, None)
    with pytest.raises(ExcavatorPinError):
        motion_library._load_task_script(near)
    with pytest.raises(LibraryError, match=r"\[truck\]|unreachable"):
        motion_library._fast_task_script(near)


def test_no_grade_is_none_not_0_and_old_indexes_still_read(library_built, motion_library):
    """A library without a grade shows dig_depth null / none (0.0 is only the key's placeholder)."""
    entries, _ = read_index(library_built["lib"])
    assert entries and all(e["params"]["dig_depth"] is None for e in entries.values())
    e = next(iter(entries.values()))
    assert "dig_depth = none" in (library_built["lib"] / e["folder"] / "script.toml").read_text()
    r = motion_library.query(dig_x=7.3, truck_swing=1.4)
    assert r.provenance["library"]["task"]["dig_depth"] is None
    fit = json.loads((library_built["lib"] / "fit" / "fit.json").read_text())
    assert all(g["fixed"]["dig_depth"] is None for g in fit["groups"])
    old = {**e, "params": {**e["params"], "dig_depth": 0.0}}  # an index written before: the same task and key
    assert Task.from_entry(old) == Task.from_entry(e) and Task.from_entry(old).key == e["key"]


def test_a_generated_motion_records_the_hydraulics_it_was_checked_with(motion_library, tmp_path):
    """result.json's ``hydraulics`` of a generated (or retimed) query was null: it is what a plan records, the
    same as the polished plan's of that task (circuit, its work mode, the reserves)."""
    task = {"dig_x": 7.3, "truck_swing": 1.45}
    gen = motion_library.query(**task)
    pol = motion_library.query(**task, polish=True)
    assert pol.hydraulics and gen.hydraulics == pol.hydraulics
    assert motion_library.query(**task, retime=True).hydraulics == pol.hydraulics
    motion_library.save(gen, tmp_path / "q")
    assert json.loads((tmp_path / "q" / "result.json").read_text())["hydraulics"] == pol.hydraulics


def test_a_generated_motion_says_nothing_was_minimised_for_it(motion_library, tmp_path):
    """result.json's ``minimised`` of a generated query said "cycle duration" with its duration as the value,
    though nothing was optimised: it now says so (value null); a polished result names the cycle duration."""
    task = {"dig_x": 7.3, "truck_swing": 1.45}
    gen, pol = motion_library.query(**task), motion_library.query(**task, polish=True)
    motion_library.save(gen, tmp_path / "q")
    m = json.loads((tmp_path / "q" / "result.json").read_text())["minimised"]
    assert m["value"] is None and m["quantity"].startswith("nothing: generated by the motion library")
    assert "cycle duration" in m["quantity"]  # what the library's (min-time-direct) plans minimised
    assert pol.minimised() == {"quantity": "cycle duration", "value": pol.duration, "unit": "s"}


def test_generated_control_points_are_kept_in_the_strokes_ranges(motion_library, monkeypatch):
    """An interpolated control point can land just outside a stroke's range (1e-6 m on the 20 t machine): the
    motion then could not be evaluated at all and the query (and its polish) stopped with LoopClosureError.
    The query clips the control points to the ranges, as the planner bounds its own; it then generates (and
    polishes) as ever."""
    from excavator_pin.errors import LoopClosureError
    from excavator_pin.libraryfit import GroupFit

    task = {"dig_x": 7.3, "truck_swing": 1.45}
    real = GroupFit.predict
    hi = motion_library.model.qa_upper

    def outside(self, p, ends):
        out = real(self, p, ends)
        C, tf = out[-1]  # the return: its boom cylinder's free control points 1 mm past its longest stroke
        C = C.copy()
        C[3:-3, 1] = hi[1] + 1e-3
        return [*out[:-1], (C, tf)]

    monkeypatch.setattr(GroupFit, "predict", outside)
    script = motion_library._load_task_script(motion_library._task(task, None))[0]
    spec = script.phases[-1]
    client = phase_client(motion_library.model, spec.name, script, spec.start, spec.end)
    g, p = motion_library._group(motion_library._task(task, None), False)
    C = outside(g, p, [(s.start, s.end) for s in script.phases])[-1][0]
    with pytest.raises(LoopClosureError):  # a pose at such a control point cannot be evaluated at all
        client.evaluate(C[3:4], np.zeros((1, 4)), np.zeros((1, 4)), False)
    gen = motion_library.query(**task)
    assert all(np.all(np.asarray(ph.control_points) <= hi + 1e-12) for ph in gen.phases)
    assert np.allclose(np.asarray(gen.phases[-1].control_points)[3:-3, 1], hi[1])
    pol = motion_library.query(**task, polish=True)
    assert pol.success


def test_numpy_numbers_and_a_path_soil_are_a_task_and_other_types_are_named(motion_library):
    """np.float32 / np.int64 parameters were refused as 'expected a finite number' (not Python floats or ints),
    and soil=3 ended in a TypeError from pathlib."""
    ref = motion_library.query(dig_x=7.3, truck_swing=1.45)
    r = motion_library.query(dig_x=np.float32(7.3), truck_swing=np.float64(1.45), truck_distance=np.int64(6))
    assert r.provenance["library"]["task"]["dig_x"] == float(np.float32(7.3))
    assert abs(r.duration - ref.duration) < 1e-3 * ref.duration
    assert motion_library.query(dig_x=7.3, truck_swing=1.45, soil=Path("loam")).duration == ref.duration
    with pytest.raises(LibraryError, match=r"soil = 3: expected a preset name or a soil file of the library \["):
        motion_library.query(dig_x=7.3, truck_swing=1.45, soil=3)
    with pytest.raises(LibraryError, match=r"dig_x = np\.True_: expected a finite number \(m\)"):
        motion_library.query(dig_x=np.True_, truck_swing=1.45)


def test_retime_of_a_min_torque_motion_is_refused_by_its_options(motion_library):
    """(Its message named neither the option nor the modes it is for.) The session's library holds min-time-direct
    only: a shallow copy relabels its fit as min-torque, enough to reach the check."""
    import copy

    lib = copy.copy(motion_library)
    lib.manifest = {**motion_library.manifest, "modes": ["min-torque"]}
    lib.fits = {("min-torque", soil): g for (_, soil), g in motion_library.fits.items()}
    assert lib.query(dig_x=7.3, truck_swing=1.45).mode == "min-torque"  # the relabelled library answers
    with pytest.raises(LibraryError, match=r"retime=True / --retime: a min-torque motion keeps the script's dura"):
        lib.query(dig_x=7.3, truck_swing=1.45, retime=True)


def test_a_result_is_not_saved_into_its_library(motion_library, tmp_path):
    """save() into the library's base/ replaced the base script every later load reads (and plans/ a training
    plan's files): refused, nothing written; a folder outside it is fine."""
    r = motion_library.query(dig_x=7.3, truck_swing=1.45)
    base = motion_library.folder / "base" / "script.toml"
    before = base.read_text()
    for folder in (motion_library.folder / "base", motion_library.folder, motion_library.folder / "plans" / "x"):
        with pytest.raises(LibraryError, match="is inside the motion library .*; save to a folder outside it"):
            motion_library.save(r, folder)
    assert base.read_text() == before and not (motion_library.folder / "result.json").exists()
    assert not (motion_library.folder / "plans" / "x").exists()
    assert "script.toml" in motion_library.save(r, tmp_path / "q") and (tmp_path / "q" / "result.json").is_file()


def test_a_task_parameter_a_spec_refuses_is_refused_with_extrapolate_too(motion_library):
    """A spec's [grid] needs dig_x, dig_depth and truck_distance > 0; a query with extrapolate generated at
    dig_depth -0.8 and labelled the task "dig_depth none" (no grade). 0 stays a library without a grade's own."""
    for k, v in (("dig_x", -7.3), ("dig_depth", -0.8), ("truck_distance", 0.0)):
        task = {"dig_x": 7.3, "truck_swing": 1.45, k: v}
        with pytest.raises(LibraryError, match=rf"^{k} = {v:g} m: expected > 0 m"):
            motion_library.query(**task, extrapolate=True)
    ref = motion_library.query(dig_x=7.3, truck_swing=1.45)
    same = motion_library.query(dig_x=7.3, truck_swing=1.45, dig_depth=0.0)  # the library has no grade
    assert same.duration == ref.duration and same.provenance["library"]["task"]["dig_depth"] is None
