"""The library's polish (librarypolish.py): a query's generated motion re-planned by the planner from the
nearest plans' motion and BFGS matrices, verified, planned cold where it fails.

The library is the session's (the ``library_built`` and ``motion_library`` fixtures of conftest.py, built
once for test_library.py and this file).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from excavator_pin.cycle import phase_client, plan_cycle
from excavator_pin.library import MotionLibrary
from excavator_pin.librarybuild import INDEX
from excavator_pin.recheck import RATIO_TOL


def _dense_check(motion_library, script, phases):
    """An independent re-check of planned phases: each spline evaluated by the library's generator check on the
    planner's re-check grid of the grid it was optimised on (the samples of its own PhaseResult), with a fresh
    client of the task's script (payload chained from the dig)."""
    from excavator_pin.librarycheck import check_generated
    from excavator_pin.spline import SplineBasis

    opts, payload, out = script.options, 0.0, []
    for spec, p in zip(script.phases, phases):
        client = phase_client(motion_library.model, spec.name, script, spec.start, spec.end, payload=payload)
        basis = SplineBasis(opts.control_points, opts.degree, np.linspace(0.0, 1.0, len(p.t)))
        out.append(check_generated(client, spec.name, p.mode, p.control_points, p.tf, opts, basis))
        if spec.name == "dig":
            payload = min(p.swept_volume, motion_library.model.bucket.capacity) * script.soil.gamma
    return out


def _task_setup(lib, task: dict):
    """(group fit, its parameters, the task's script, per phase (start, end) poses, the generated cycle)."""
    t = lib._task(task, None)
    g, p = lib._group(t, False)
    script = lib._load_task_script(t)[0]
    return g, p, script, [(s.start, s.end) for s in script.phases], lib.query(**task)


def test_polish_returns_only_verified_results(motion_library):
    """Polished = the planner's verdict on a held-out task: a success holds every limit on its dense grid,
    within 1 % of a cold plan's duration, and starts on the nearest plans' grid."""
    task = {"dig_x": 7.3, "truck_swing": 1.45}
    gen = motion_library.query(**task)
    pol = motion_library.query(**task, polish=True)
    rec = pol.provenance["library"]
    assert rec["polished"] and not rec["generated"] and rec["generated_success"] is None  # not re-checked
    assert rec["generated_duration_s"] == gen.duration
    dense = motion_library.query(**task, polish=True, dense=True).provenance["library"]  # re-checked, as asked
    assert dense["generated_success"] is motion_library.query(**task, dense=True).success
    assert [s["phase"] for s in rec["solved"]] == [p.phase for p in pol.phases]
    assert all(s["solved"].startswith("min-time-direct from the library's motion") for s in rec["solved"])
    script, _, _ = motion_library._load_task_script(motion_library._task(task, None))
    cold = plan_cycle(motion_library.model, script, "min-time-direct")
    assert cold.success and pol.success
    assert abs(pol.duration - cold.duration) <= 0.01 * cold.duration
    M0 = script.options.samples
    for p, c in zip(pol.phases, _dense_check(motion_library, script, pol.phases)):
        assert "generated" not in p.message  # the planner's own message, not the generator's
        assert p.mode == "min-time-direct" and p.iterations > 0
        # re-checked on dense_factor x its optimisation grid, at least the planner's base re-check grid
        assert len(p.t) >= script.options.dense_factor * (M0 - 1) + 1
        assert all(v <= 1 + RATIO_TOL for v in p.constraint_ratios.values())
        assert c.success, c.message  # and so it is when checked again from its spline alone
        for k, v in p.constraint_ratios.items():
            assert c.constraint_ratios[k] == pytest.approx(v, rel=1e-6, abs=1e-9)


def test_polish_is_never_a_success_where_the_planner_fails(motion_library, monkeypatch):
    """A task the cold planner cannot plan (here the dump's end pose breaks a clearance limit of 5 m, so the
    planner refuses it for any duration) is not a polished success: the phase is planned cold, and fails."""
    from dataclasses import replace

    task = {"dig_x": 7.3, "truck_swing": 1.45}
    real, real_fast = motion_library._load_task_script, motion_library._fast_task_script

    def limited(script):
        ph = list(script.phases)
        ph[2] = replace(ph[2], limits=replace(ph[2].limits, clearance=5.0))
        return replace(script, phases=tuple(ph))

    def impossible(t):
        script, text, files = real(t)
        return limited(script), text, files

    monkeypatch.setattr(motion_library, "_load_task_script", impossible)  # the full script (a cold start's via poses)
    monkeypatch.setattr(motion_library, "_fast_task_script", lambda t: limited(real_fast(t)))  # query's and polish's
    cold = plan_cycle(motion_library.model, impossible(motion_library._task(task, None))[0], "min-time-direct")
    pol = motion_library.query(**task, polish=True)
    assert not cold.phases[2].success
    assert not pol.success and not pol.phases[2].success
    assert pol.phases[2].message.startswith("planned cold (the polish failed")
    assert pol.provenance["library"]["solved"][2]["solved"].startswith("min-time-direct cold")


def _phase_problem(motion_library, script, k, dig=None):
    """(client, boundary conditions, script tf) of phase k of a task script, the payload from the dig result."""
    from excavator_pin.cycle import phase_client
    from excavator_pin.soil import SoilModel
    from excavator_pin.spline import BoundaryConditions

    spec, model = script.phases[k], motion_library.model
    payload = min(dig.swept_volume, model.bucket.capacity) * script.soil.gamma if k else 0.0
    sm = SoilModel.for_bucket(script.soil, script.terrain, model.bucket)
    client = phase_client(
        model, spec.name, script, spec.start, spec.end, payload=payload, soil_model=sm, limits=spec.limits
    )
    return client, BoundaryConditions(spec.start, spec.end), spec.tf


def test_polish_that_fails_is_planned_cold(motion_library, monkeypatch):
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
    real_load = motion_library._load_task_script
    monkeypatch.setattr(motion_library, "_load_task_script", lambda t: loads.append(t) or real_load(t))
    r = motion_library.query(dig_x=7.3, truck_swing=1.4, polish=True)
    dig = r.phases[0]
    assert r.success and "planned cold (the polish failed: SLSQP did not converge: test)" in dig.message
    assert r.provenance["library"]["solved"][0]["solved"].startswith("min-time-direct cold")
    assert len(loads) == 1  # the full script, once, for the cold start's via poses
    script = real_load(loads[0])[0]
    via = script.phases[0].guess()
    assert via is not None and len(via) > 2
    cold = real(*_phase_problem(motion_library, script, 0), options=script.options, guess=via)
    assert dig.tf == pytest.approx(cold.tf, rel=1e-9) and dig.iterations > cold.iterations


def test_build_stores_each_plans_bfgs_matrices(motion_library):
    """Every stored plan keeps, per phase, SLSQP's final BFGS matrix over the same variables (free control
    points and tf): one size per phase across the library, positive definite, listed in its index entry."""
    from excavator_pin.libraryindex import read_hessians
    from excavator_pin.sqp import unpack

    sizes = {}
    for e in motion_library.entries.values():
        if not e["success"]:
            continue
        mats = read_hessians(motion_library.folder / e["folder"])
        for ph in e["phases"]:
            n = np.asarray(ph["control_points"])[3:-3].size + 1
            assert ph["hessians"] == ["min-time-direct"]
            h = mats[(ph["phase"], "min-time-direct")]
            assert len(h) == n * (n + 1) // 2
            sizes.setdefault(ph["phase"], set()).add(len(h))
            assert np.all(np.linalg.eigvalsh(unpack(h, n)) > 0)
    assert sizes and all(len(v) == 1 for v in sizes.values())


def test_polish_starts_from_the_nearest_plans_matrix(motion_library, monkeypatch):
    """A polish's start carries the nearest plan's matrix per phase (the mean of k with k_hessian = k; none for
    the phases of HESSIAN_SKIP), and the polish from it says so and returns the planner's verified result."""
    import excavator_pin.librarypolish as lp
    from excavator_pin.sqp import pack, unpack

    task = {"dig_x": 7.3, "truck_swing": 1.45}
    g, p, script, ends, gen = _task_setup(motion_library, task)
    default = motion_library._starts(g, p, ends, gen)
    assert [not d.hessians for d in default] == [s.name in lp.HESSIAN_SKIP for s in script.phases]
    monkeypatch.setattr(lp, "HESSIAN_SKIP", ())
    near = g.nearest(p, 3)
    mats = [motion_library._matrices(g.keys[int(i)]) for i in near]
    one = motion_library._starts(g, p, ends, gen)
    three = lp.polish_starts(g, p, ends, gen, motion_library.entries, 3, matrices=motion_library._matrices, k_hessian=3)
    none = lp.polish_starts(g, p, ends, gen, motion_library.entries, 3)
    for j, spec in enumerate(script.phases):
        key = (spec.name, "min-time-direct")
        assert np.array_equal(one[j].hessians["min-time-direct"], mats[0][key])
        n = np.asarray(gen.phases[j].control_points)[3:-3].size + 1
        mean = sum(unpack(m[key], n) for m in mats) / 3
        assert np.allclose(unpack(three[j].hessians["min-time-direct"], n), mean, rtol=1e-10, atol=1e-12)
        assert np.allclose(three[j].hessians["min-time-direct"], pack(mean))
        assert none[j].hessians == {}
    pol = motion_library.query(**task, polish=True)
    assert pol.success
    assert all(
        "SLSQP started from the nearest plans' BFGS matrix" in s["solved"] for s in pol.provenance["library"]["solved"]
    )
    cold = plan_cycle(motion_library.model, script, "min-time-direct")
    assert abs(pol.duration - cold.duration) <= 0.01 * cold.duration
    for c in _dense_check(motion_library, script, pol.phases):
        assert c.success, c.message  # verified again from its spline alone


def test_floored_raises_only_the_small_eigenvalues():
    """The polish's start matrix: eigenvalues below the floor raised to it, the others and their eigenvectors
    kept; the floor times the identity without a matrix."""
    from excavator_pin.librarypolish import floored
    from excavator_pin.sqp import pack, unpack

    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    w = np.array([1e-3, 0.5, 20.0, 150.0, 2e3, 1e4])
    B = (Q * w) @ Q.T
    F = unpack(floored(pack(B), 6, 100.0), 6)
    np.testing.assert_allclose(np.linalg.eigvalsh(F), np.sort(np.maximum(w, 100.0)), rtol=1e-9)
    np.testing.assert_allclose(F @ Q[:, 5], 1e4 * Q[:, 5], rtol=1e-9)  # a large eigenvalue's direction kept
    np.testing.assert_allclose(unpack(floored(None, 4, 100.0), 4), 100.0 * np.eye(4))


def test_direct_polish_starts_slsqp_from_a_floored_matrix(motion_library, monkeypatch):
    """Each phase of a direct polish starts SLSQP from a matrix whose eigenvalues are at least POLISH_SCALE
    and stops at the polish's tolerances:
    the dig (no neighbour's matrix, HESSIAN_SKIP) from POLISH_SCALE I, the others from the nearest plan's
    matrix floored; the result is the planner's, verified as ever."""
    import excavator_pin.librarypolish as lp
    from excavator_pin.sqp import unpack

    seen = []
    real = lp.solve_min_time_direct

    def spy(client, bc, tf, *, hessian=None, x0=None, **kw):
        n = x0.size + 1
        seen.append((kw["phase"], np.linalg.eigvalsh(unpack(hessian, n)), n))
        # the polish's stop (the cold plan's: rtol 1e-7, at least two iterations, rows to 1e-6)
        assert kw["rtol"] == lp.POLISH_RTOL and kw["rtol_from_start"] and kw["row_tol"] == lp.POLISH_ROW_TOL
        return real(client, bc, tf, hessian=hessian, x0=x0, **kw)

    monkeypatch.setattr(lp, "solve_min_time_direct", spy)
    pol = motion_library.query(dig_x=7.3, truck_swing=1.45, polish=True)
    assert pol.success and [p for p, _, _ in seen] == [p.phase for p in pol.phases]
    for phase, w, _ in seen:
        assert np.min(w) >= lp.POLISH_SCALE * (1 - 1e-9)
        if phase in lp.HESSIAN_SKIP:
            np.testing.assert_allclose(w, lp.POLISH_SCALE, rtol=1e-9)
    assert any(np.max(w) > 1.01 * lp.POLISH_SCALE for _, w, _ in seen)  # a neighbour's matrix, not only 100 I
    solved = [s["solved"] for s in pol.provenance["library"]["solved"]]
    assert all(("100 I" in s) == (p.phase in lp.HESSIAN_SKIP) for s, p in zip(solved, pol.phases))


def test_min_torque_polish_solves_with_the_polishs_stop(motion_library, monkeypatch):
    """A min-torque polish of a phase: solve_min_torque at the script's duration from the generated start, with
    the polish's stop (POLISH_RTOL from the start, rows to POLISH_ROW_TOL) and the neighbour's matrix as stored
    (not floored); the result is the planner's verified one."""
    import excavator_pin.librarypolish as lp
    from excavator_pin.spline import BoundaryConditions

    seen = []
    real = lp.solve_min_torque

    def spy(client, bc, tf, **kw):
        seen.append(kw)
        return real(client, bc, tf, **kw)

    monkeypatch.setattr(lp, "solve_min_torque", spy)
    task = {"dig_x": 7.3, "truck_swing": 1.45}
    g, p, script, ends, gen = _task_setup(motion_library, task)
    k = [s.name for s in script.phases].index("return")
    spec, start = script.phases[k], motion_library._starts(g, p, ends, gen)[k]
    start.hessians = {}
    client = phase_client(motion_library.model, spec.name, script, spec.start, spec.end)
    labels = {"phase": spec.name}
    r, what = lp._polish_phase(
        "min-torque", client, BoundaryConditions(spec.start, spec.end), spec, script.options, None, labels, start, False
    )
    assert r.success and r.mode == "min-torque" and r.tf == spec.tf and what.startswith("min-torque from")
    assert seen[0]["rtol"] == lp.POLISH_RTOL and seen[0]["rtol_from_start"] and seen[0]["row_tol"] == lp.POLISH_ROW_TOL
    assert seen[0]["hessian"] is None  # no matrix: SLSQP's identity, as a cold min-torque solve


def test_shorter_duration_check_passes_over_a_shape_the_machine_cannot_follow(motion_library):
    """min-time's shorter-duration check time-scales the nearest plans' shapes on the task's end poses; one that
    takes a stroke past its range (the evaluation raises) is no evidence and is passed over, not an error that
    stops the query; the next shape is still judged (here one that holds every limit 1 % shorter)."""
    from types import SimpleNamespace

    import excavator_pin.librarypolish as lp
    from excavator_pin.errors import ExcavatorPinError
    from excavator_pin.spline import BoundaryConditions
    from excavator_pin.transcription import _Problem

    task = {"dig_x": 7.3, "truck_swing": 1.45}
    script = motion_library._load_task_script(motion_library._task(task, None))[0]
    gen = motion_library.query(**task)
    k = [s.name for s in script.phases].index("return")
    spec, ph = script.phases[k], gen.phases[k]
    client = phase_client(motion_library.model, spec.name, script, spec.start, spec.end)
    bc, opts = BoundaryConditions(spec.start, spec.end), script.options
    good = np.asarray(ph.control_points, float)
    bad = good.copy()
    bad[3:-3, 1] = client.q_upper[1] + 0.5  # the boom cylinder 0.5 m past its longest stroke
    prob = _Problem(client, bc, opts, opts.samples)
    with pytest.raises(ExcavatorPinError):
        prob.evaluate(bad[3:-3].reshape(-1), ph.tf, derivatives=False)
    slow = SimpleNamespace(tf=1.3 * ph.tf, control_points=good)  # 1.3x the generated duration: feasible shorter
    assert lp._shorter_feasible(client, bc, opts, slow, [bad], "return") is None
    assert lp._shorter_feasible(client, bc, opts, slow, [bad, good], "return") == pytest.approx(
        1.3 * ph.tf * (1 - opts.tf_tol)
    )


def test_library_without_matrices_still_loads_and_polishes(library_built, tmp_path):
    """A library built before the matrices were stored (no hessians.npz, no "hessians" in its index) loads,
    fits and polishes from the identity, exactly as a polish told to use no matrix."""
    import shutil

    import excavator_pin.librarypolish as lp

    old = tmp_path / "old"
    shutil.copytree(library_built["lib"], old)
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
        ident = MotionLibrary.load(library_built["lib"])
        ident.fit()
        same = ident.query(**task, polish=True)
    finally:
        lp.HESSIAN_NEIGHBOURS = k
    assert same.duration == pol.duration
    assert [p.iterations for p in same.phases] == [p.iterations for p in pol.phases]


def test_min_time_polish_says_what_it_solved(motion_library):
    """min-time: the polish is the direct formulation's, labelled min-time-direct (line search not run);
    search=True runs min-time's line search below it, never longer."""
    from excavator_pin.librarypolish import polish_cycle

    task = motion_library._task({"dig_x": 7.3, "truck_swing": 1.45}, None)
    g, p = motion_library._group(task, False)
    script = motion_library._load_task_script(task)[0]
    ends = [(s.start, s.end) for s in script.phases]
    gen = motion_library._recheck(task, motion_library._fast_task_script(task), g.predict(p, ends))
    starts = motion_library._starts(g, p, ends, gen)
    quick = polish_cycle(motion_library.model, script, "min-time", starts)
    assert quick.mode == "min-time-direct" and quick.success
    for ph, s in zip(quick.phases, quick._polish):
        assert ph.mode == "min-time-direct" and "line search below it not run" in ph.message
        assert "line search not run" in s["solved"]
    full = polish_cycle(motion_library.model, script, "min-time", starts[:1] + starts[1:], search=True)
    assert full.mode == "min-time" and full.success
    for a, b in zip(quick.phases, full.phases):
        assert b.mode == "min-time" and b.tf <= a.tf * (1 + 1e-9)


def test_min_time_polish_starts_from_the_direct_plans_where_the_library_has_them(motion_library, monkeypatch):
    """A min-time polish (the direct formulation) starts from the min-time-direct group's generated motion, grids
    and matrices when that group covers the task, keeping the min-time plans' shapes for the shorter-duration
    check; without it, or outside its hull, from the min-time group's own."""
    import dataclasses

    from excavator_pin.libraryfit import PhaseFit

    d = motion_library.fits[("min-time-direct", "loam")]
    # a stand-in min-time group: the same plans with every phase's mean feature shifted (other motions)
    shifted = {n: PhaseFit(f.mean + 1e-3, f.axes, f.params, f.coeffs, f.explained) for n, f in d.phases.items()}
    mt = dataclasses.replace(d, mode="min-time", phases=shifted)
    monkeypatch.setitem(motion_library.fits, ("min-time", "loam"), mt)
    task = dataclasses.replace(motion_library._task({"dig_x": 7.3, "truck_swing": 1.45}, None), mode="min-time")
    p = np.array([getattr(task, a) for a in mt.axes])
    script = motion_library._fast_task_script(task)
    ends = [(s.start, s.end) for s in script.phases]
    gen = motion_library._recheck(task, script, mt.predict(p, ends))
    starts, start_mode = motion_library._polish_starts(task, mt, p, ends, gen)
    assert start_mode == "min-time-direct"
    own = motion_library._starts(mt, p, ends, gen)
    for s, (C, tf), o, ph in zip(starts, motion_library._predict(d, p, ends), own, gen.phases):
        assert np.array_equal(s.control_points, C) and s.tf == tf
        assert not np.allclose(s.control_points, ph.control_points)  # not the min-time group's motion
        assert s.source == "the library's min-time-direct motion"
        assert all(np.array_equal(a[0], b[0]) for a, b in zip(s.neighbours, o.neighbours))
    # outside the direct group's hull (or without it): the min-time group's own start
    monkeypatch.setattr(type(d), "contains", lambda self, x, tol=1e-9: self is not d)
    starts, start_mode = motion_library._polish_starts(task, mt, p, ends, gen)
    assert start_mode == "min-time" and all(s.source is None for s in starts)
    for s, ph in zip(starts, gen.phases):
        assert np.array_equal(s.control_points, ph.control_points)


def test_query_and_polish_run_with_the_planners_blas_threads(motion_library, monkeypatch):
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
    real_load = motion_library._load_task_script
    monkeypatch.setattr(motion_library, "_load_task_script", lambda t: loads.append(t) or real_load(t))
    motion_library.query(dig_x=7.3, truck_swing=1.45, polish=True)
    assert loads == []  # a polish that needs no cold start never reads the full script
    assert len(seen) == 1  # a polish does not re-check the generated motion it starts from
    motion_library.query(dig_x=7.3, truck_swing=1.45)
    assert len(seen) == 5 and set(seen) == {motion_library.script.options.blas_threads} == {1}
    assert blas() == before
