"""The automatic hydraulic reserve: the search's verdict against the simulator, its record, resume and bad input.

Cheap by construction: the searches simulate a phase or two (the lift rides the swing relief at reserve 1, the
dump tracks there) with a looser integrator tolerance than the CLI's and a coarse bisection; the plans are the
default script's (min-time-direct, deterministic). The chosen plan is simulated again, read back from its saved
folder, and every tried reserve above the chosen one must have failed.
"""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import replace

import pytest

import excavator_pin as ep
from excavator_pin.cycle import CycleResult, load_script
from excavator_pin.reservesearch import (
    ReserveSearch,
    ReserveSearchOptions,
    check_reserve,
    search_reserve,
    with_reserve,
)
from excavator_pin.simulate import SimulationOptions, simulate_cycle

#: a looser integrator than the CLI's rtol 1e-5 / 10 ms (the lift's swing error moves by 0.006 deg, its swing
#: port peak by < 0.01 MPa; the verdicts of the test are the simulator's at these settings, whatever they are)
CHEAP = {"rtol": 1e-3, "max_step": 0.05, "wall_limit": 300.0}


@pytest.fixture(scope="module")
def searched(model, tmp_path_factory):
    """Per-phase search on lift + dump: the lift rides the swing relief at reserve 1, the dump tracks there."""
    work = tmp_path_factory.mktemp("reserve") / "attempts"
    opt = ReserveSearchOptions(
        r_min=0.7, tolerance=0.15, simulation=SimulationOptions(phases=("lift", "dump"), **CHEAP)
    )
    lines: list[str] = []
    rec, chosen = search_reserve(model, None, "min-time-direct", opt, workdir=work, progress=lines.append)
    return rec, chosen, work, opt, lines


def test_the_chosen_reserve_tracks_and_a_larger_tried_one_does_not(model, searched):
    rec, chosen, work, opt, lines = searched
    assert rec.tracked and rec.verdict == "tracked" and chosen is not None, rec.lines()
    best = rec.best
    assert best.kind == "cycle" and best.tracked and best.phases == ["lift", "dump"]
    assert all(opt.r_min <= r <= 1.0 for r in best.reserves.values()) and min(best.reserves.values()) < 1.0
    # the plan is the one planned at those reserves, and it tracks when simulated again from its saved folder
    again = CycleResult.load(work / best.plan)
    assert again.hydraulics["reserves"] == best.reserves
    assert again.duration == pytest.approx(chosen.duration, rel=1e-12) == pytest.approx(best.duration, rel=1e-12)
    sim = simulate_cycle(model, again, opt.simulation)
    assert not sim.failed and sim.to_dict()["swing_deg"]["max"] == pytest.approx(best.tracking["swing_deg"]["max"])
    # reserve 1 failed; the lift alone failed there and the dump alone tracked
    first = rec.attempts[0]
    assert first.kind == "cycle" and set(first.reserves.values()) == {1.0} and first.tracked is False and first.reason
    alone = {a.phases[0]: a for a in rec.attempts[1:3]}
    assert alone["lift"].kind == "phase" and alone["lift"].tracked is False and alone["dump"].tracked is True

    # a slightly larger tried reserve does not track: an attempt on the same phases or some of them, with
    # reserves at least the chosen ones there and at most the bisection's tolerance above
    def above(a):
        d = [a.reserves[p] - best.reserves[p] for p in a.phases]
        return a.planned and min(d) >= -1e-12 and 0 < max(d) <= opt.tolerance + 1e-9

    assert any(above(a) and a.tracked is False for a in rec.attempts)
    for b in rec.brackets.values():
        assert b["tracked"] is not None and 0 < b["failed"] - b["tracked"] <= opt.tolerance + 1e-9, rec.brackets
    # a smaller reserve is a slower plan (the reserve is the price of tracking)
    assert best.phase_durations["lift"] > first.phase_durations["lift"]
    assert rec.simulations == len(rec.attempts) and rec.plans == len({a.plan for a in rec.attempts})
    assert any("tracked" in t for t in lines) and lines[-1].startswith("tracked at reserve")


def test_the_record_round_trips_and_a_rerun_reuses_every_attempt(model, searched, tmp_path):
    rec, chosen, work, opt, _ = searched
    path = rec.save(tmp_path)
    assert path.name == "reserve_search.json"
    back = ReserveSearch.load(tmp_path)
    assert back.to_dict() == json.loads(path.read_text()) == json.loads(json.dumps(rec.to_dict()))
    assert back.best.reserves == rec.best.reserves and back.lines() == rec.lines()
    # the work folder holds every attempt: a rerun plans and simulates nothing and comes to the same record
    again, plan = search_reserve(model, None, "min-time-direct", opt, workdir=work)
    assert again.plans == 0 and again.simulations == 0
    assert all(a.reused for a in again.attempts)
    # ... and its record carries what the first run spent on them: each reused plan's CPU once, every simulation's
    spent = sum(a.plan_cpu_s + a.sim_cpu_s for a in rec.attempts)
    assert spent > 0 and again.earlier_cpu_s == pytest.approx(spent, rel=1e-9)
    assert all(a.earlier_cpu_s == 0 for a in rec.attempts) and rec.earlier_cpu_s == 0
    assert f"reused from an earlier run, which spent CPU {spent:.0f} s" in again.lines()[-1]
    assert "reused" not in rec.lines()[-1]
    assert [(a.reserves, a.tracked, a.duration) for a in again.attempts] == [
        (a.reserves, a.tracked, a.duration) for a in rec.attempts
    ]
    assert plan.duration == pytest.approx(chosen.duration, rel=1e-12)
    # a torn record is refused with its name
    (tmp_path / "reserve_search.json").write_text('{"attempts": [')
    with pytest.raises(ep.ExcavatorPinError, match="reserve_search.json"):
        ReserveSearch.load(tmp_path)


def test_nothing_tracks_is_reported_failed(model, tmp_path):
    """A run the wall-time guard stops (unfinished, so not a pass): the search is FAILED with no chosen plan."""
    sim = SimulationOptions(phases=("dump",), wall_limit=0.2)
    rec, chosen = search_reserve(model, None, "min-time-direct", ReserveSearchOptions(r_min=1.0, simulation=sim))
    assert chosen is None and not rec.tracked and rec.verdict == "FAILED" and rec.best is None
    assert len(rec.attempts) == 1 and rec.attempts[0].tracked is False and "unfinished" in rec.attempts[0].reason
    assert rec.lines()[0].startswith("reserve search FAILED") and rec.to_dict()["reserve"] is None
    rec.save(tmp_path / "r.json")
    assert ReserveSearch.load(tmp_path / "r.json").verdict == "FAILED"


def test_bad_reserves_and_table1_are_refused(model, tmp_path):
    for bad in (0.4, 1.01, float("nan"), True, "0.9"):
        with pytest.raises(ep.ExcavatorPinError, match="from 0.5 to 1"):
            check_reserve(bad)
    script = load_script(model)
    with pytest.raises(ep.ExcavatorPinError, match="reserve of lift"):
        with_reserve(script, {"dig": 1.0, "lift": 0.3, "dump": 1.0, "return": 1.0})
    with pytest.raises(ep.ExcavatorPinError, match="no reserve for the phases"):
        with_reserve(script, {"dig": 0.9})
    s = with_reserve(script, {"dig": 1.0, "lift": 0.8, "dump": 1.0, "return": 0.9})
    assert [p.limits.reserve for p in s.phases] == [1.0, 0.8, 1.0, 0.9] and s.limits.reserve == 0.8
    for kw, what in (({"r_min": 0.3}, "r_min"), ({"tolerance": 0.0}, "tolerance"), ({"strategy": "x"}, "strategy")):
        with pytest.raises(ep.ExcavatorPinError, match=what):
            ReserveSearchOptions(**kw)
    with pytest.raises(ep.ExcavatorPinError, match="circuit hydraulics"):
        search_reserve(model, replace(script, hydraulics="table1"), "min-time-direct")


def _cli(args):
    from excavator_pin.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(args)
    return rc, out.getvalue(), err.getvalue()


def test_cli_reserve_auto_writes_a_plan_folder_and_the_record(tmp_path, monkeypatch):
    """The dump tracks at reserve 1: one attempt, --out is a plan folder with the record; a rerun reuses it; a
    search where nothing tracks exits 1, writes no plan, and leaves the successful folder as it was."""
    out = tmp_path / "auto"
    args = ["plan", "--mode", "min-time-direct", "--reserve", "auto", "--reserve-min", "1", "--track-phases", "dump",
            "--no-figures", "--out", str(out)]  # fmt: skip
    rc, text, err = _cli(args)
    assert rc == 0, err
    assert "reserve search: tracked at reserve 1" in text and "reserve search: #0 cycle dump" in err
    summary = json.loads((out / "result.json").read_text())
    assert summary["success"] and summary["reserve_search"]["verdict"] == "tracked"
    assert summary["reserve_search"]["reserve"]["dump"] == 1.0 and summary["hydraulics"]["reserve"] == 1.0
    rec = ReserveSearch.load(out)
    assert rec.tracked and rec.options["simulated_phases"] == ["dump"]
    assert (out / "attempts" / rec.best.plan / "result.json").is_file() and not (tmp_path / "auto.attempts").exists()
    assert CycleResult.load(out).duration == pytest.approx(rec.best.duration, rel=1e-12)
    # the same command again: the earlier output's attempts are reused (nothing planned or simulated)
    rc, text, err = _cli(args)
    assert rc == 0 and "[reused]" in err and ReserveSearch.load(out).simulations == 0, err
    # nothing tracks: the simulations stopped by a wall-time guard of 0.2 s (unfinished runs never pass)
    from excavator_pin import reservesearch

    real = reservesearch.simulate_cycle
    monkeypatch.setattr(reservesearch, "simulate_cycle", lambda m, r, o: real(m, r, replace(o, wall_limit=0.2)))
    before = (out / "result.json").read_text()
    rc, text, err = _cli([*args[:-2], "--track-tolerance", "40", "--out", str(out)])
    assert rc == 1 and "reserve search FAILED" in err and "kept as it was" in err, err
    assert (out / "result.json").read_text() == before
    failed = tmp_path / "auto-failed"
    assert ReserveSearch.load(failed).verdict == "FAILED" and not (failed / "result.json").exists()
    assert (failed / "reserve_search.md").read_text().startswith("reserve search FAILED")


def test_cli_numeric_reserve_and_bad_values(searched, tmp_path):
    """--reserve R plans every phase at R; a phase's plan depends on its own reserve only, so the lift is the
    search's lift at the same reserve."""
    rec = searched[0]
    r = rec.best.reserves["lift"]
    assert r < 1.0
    rc, _, err = _cli(
        ["plan", "--mode", "min-time-direct", "--reserve", f"{r}", "--no-figures", "--out", str(tmp_path / "n")]
    )
    assert rc == 0, err
    res = CycleResult.load(tmp_path / "n")
    assert res.hydraulics["reserve"] == r
    tf = {p.phase: p.tf for p in res.phases}
    assert tf["lift"] == pytest.approx(rec.best.phase_durations["lift"], rel=1e-6)
    assert tf["dig"] > rec.attempts[0].phase_durations["dig"]  # at R, not at reserve 1
    for args, what in (
        (["--reserve", "1.2"], "--reserve = 1.2: expected a fraction"),
        (["--reserve", "half"], "--reserve 'half'"),
        (["--reserve-min", "0.8"], "--reserve-min: only with --reserve auto"),
        (["--reserve", "auto", "--reserve-min", "0.2"], "--reserve-min: r_min = 0.2"),
        (["--reserve", "auto", "--track-phases", "dig,fly"], "--track-phases"),
        (["--reserve", "auto", "--hydraulics", "table1"], "needs the circuit hydraulics"),
        (["--reserve", "0.8", "--hydraulics", "table1"], "'table1' hydraulics, whose rows have no reserve"),
    ):
        rc, _, err = _cli(["plan", *args, "--out", str(tmp_path / "bad")])
        assert rc == 2 and what in err and err.count("\n") == 1, (args, err)
    assert not (tmp_path / "bad").exists()


def test_cli_interrupted_search_keeps_its_attempts_and_resumes(tmp_path, monkeypatch):
    """SIGINT during the first simulation: exit 130, --out not written, the finished plan kept in OUT.attempts;
    the rerun reuses that plan (plans nothing) and goes on."""
    import signal

    from excavator_pin import reservesearch
    from excavator_pin.cli._common import Interrupted

    def interrupted(m, r, o):
        raise Interrupted(signal.SIGINT)

    monkeypatch.setattr(reservesearch, "simulate_cycle", interrupted)
    out = tmp_path / "auto"
    args = ["plan", "--mode", "min-time-direct", "--reserve", "auto", "--reserve-min", "1", "--track-phases", "dump",
            "--no-figures", "--out", str(out)]  # fmt: skip
    rc, _, err = _cli(args)
    assert rc == 130 and f"{out} is unchanged" in err and not out.exists(), err
    kept = tmp_path / "auto.attempts" / "plan-r1.0000"
    assert CycleResult.load(kept).success
    real = simulate_cycle
    monkeypatch.setattr(reservesearch, "simulate_cycle", lambda m, r, o: real(m, r, replace(o, wall_limit=0.2)))
    rc, _, err = _cli(args)
    rec = ReserveSearch.load(tmp_path / "auto")
    assert rc == 1 and rec.plans == 0 and rec.simulations == 1 and rec.verdict == "FAILED", err


class _Run:
    """What the search reads of a simulation: ``to_dict()``."""

    def __init__(self, d: dict) -> None:
        self.d = d

    def to_dict(self) -> dict:
        return self.d


def _threshold_simulator(alone: dict, together: dict):
    """A stand-in for the forward simulation with known answers: a phase simulated alone tracks when its reserve is
    at most ``alone[phase]``, phases simulated together when each is at most ``together[phase]``."""

    def run(model, result, options):
        r = result.hydraulics["reserves"]
        phases = options.phases or ("dig", "lift", "dump", "return")
        limit = alone if len(phases) == 1 else together
        bad = [p for p in phases if r[p] > limit[p] + 1e-12]
        mm = {n: {"max": 1.0, "rms": 0.5} for n in ("boom", "arm", "bucket")}
        per = {p: {"stroke_max_mm": {"boom": 1.0}, "swing_max_deg": 3.0 if p in bad else 0.5} for p in phases}
        return _Run(
            {
                "failed": bool(bad),
                "reasons": [f"swing error 3.00 deg > 2.00 deg ({p})" for p in bad],
                "tracking_mm": mm,
                "swing_deg": {"max": 3.0 if bad else 0.5, "rms": 0.1},
                "per_phase": per,
                "peak_pressure_MPa": {},
                "wall_time_s": 0.0,
            }
        )

    return run


def test_the_search_logic_against_known_thresholds(model, monkeypatch, tmp_path):
    """With a stand-in simulator whose answers are known (the plans are real, min-time-direct), each strategy ends
    within one step below the thresholds: per phase with a cap on the phase the whole run blames, uniform, a
    phase that tracks at no reserve (FAILED), and a failed plan retried warm."""
    from excavator_pin import reservesearch

    ones = dict.fromkeys(("dig", "lift", "dump", "return"), 1.0)
    alone = {**ones, "lift": 0.8, "return": 0.8}
    together = {**alone, "return": 0.7}  # the return fails in the whole cycle below its own threshold
    monkeypatch.setattr(reservesearch, "simulate_cycle", _threshold_simulator(alone, together))
    real_plan = reservesearch.plan_cycle
    calls = []

    def plan(model, script, mode, **kw):  # the first cold plan at lift 0.75 fails; its warm retry does not
        res = real_plan(model, script, mode, **kw)
        calls.append(kw.get("initial") is not None)
        if script.phases[1].limits.reserve == 0.75 and not any(calls):
            res.phases[1].success, res.phases[1].message = False, "stand-in SLSQP failure"
        return res

    monkeypatch.setattr(reservesearch, "plan_cycle", plan)
    work = tmp_path / "w"
    step = 0.1
    rec, chosen = search_reserve(model, None, "min-time-direct", ReserveSearchOptions(tolerance=step), workdir=work)
    assert rec.tracked, rec.lines()
    r = rec.best.reserves
    assert r["dig"] == r["dump"] == 1.0, rec.lines()
    assert alone["lift"] - step < r["lift"] <= alone["lift"] and together["return"] - step < r["return"] <= 0.7
    assert "cap return" in rec.brackets and rec.brackets["lift"]["failed"] - rec.brackets["lift"]["tracked"] <= step
    assert rec.best.duration == min(a.duration for a in rec.attempts if a.kind == "cycle" and a.tracked)
    warm = [a for a in rec.attempts if a.reserves["lift"] == 0.75]
    assert warm[0].planned and warm[0].warm_start == "plan-r1.0000" and calls.count(True) == 1  # the only plan then
    assert all(a.planned and a.warm_start is None for a in warm[1:] if a.plan != warm[0].plan)
    # uniform: one reserve, within a step below the smallest threshold of the simulated phases
    monkeypatch.setattr(reservesearch, "plan_cycle", real_plan)
    opt = ReserveSearchOptions(tolerance=step, strategy="uniform")
    rec, _ = search_reserve(model, None, "min-time-direct", opt, workdir=work)  # reuses the plans at reserve 1
    assert set(rec.best.reserves.values()) == {rec.brackets["cycle"]["tracked"]}
    assert 0.7 - step < rec.brackets["cycle"]["tracked"] <= 0.7 < rec.brackets["cycle"]["failed"]
    # a phase that tracks at no reserve down to r_min: FAILED, its bracket says so, r_min was tried
    monkeypatch.setattr(reservesearch, "simulate_cycle", _threshold_simulator({**alone, "lift": 0.4}, together))
    rec, chosen = search_reserve(model, None, "min-time-direct", ReserveSearchOptions(tolerance=0.1, r_min=0.6))
    assert chosen is None and rec.verdict == "FAILED" and rec.brackets["lift"]["tracked"] is None
    assert any(a.reserves["lift"] == 0.6 and a.tracked is False for a in rec.attempts)
