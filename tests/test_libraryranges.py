"""Range checks of a motion library's task parameters (:mod:`excavator_pin.libraryranges`) and the query and
build summaries that use them.

* a spec's ``dig_depth`` in mm and a grid truck on the machine are refused before anything is planned (no
  library folder is made); the figures the messages give are the machine's own (workspace, placement test);
* a query's mm / degrees are named as such before the hull is consulted, and ordinary values cost no
  workspace computation;
* ``outside_fit`` / ``successful_values`` on a small fit: the grade of a library without one counts as an
  extrapolation, and a range leaves the failed plans out;
* the CLI: a two-plan build prints no 10,000-plan projection, a query prints its energy and says when it was
  extrapolated, a fit without a varying parameter warns.
"""

from __future__ import annotations

import json
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from excavator_pin.librarybuild import build_library
from excavator_pin.libraryindex import LibraryError
from excavator_pin.libraryranges import check_query_units, outside_fit, successful_values
from excavator_pin.libraryspec import LibrarySpecError, Task, load_spec


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "excavator_pin", *args]


def test_spec_dig_depth_in_mm_is_refused_before_planning(tmp_path, model):
    from excavator_pin.kinematics import workspace

    p = tmp_path / "spec.toml"
    p.write_text('modes = ["min-time-direct"]\n[grid]\ndig_depth = [600, 800]\n')
    with pytest.raises(LibrarySpecError, match=r"\[grid\] dig_depth = 800: expected m") as exc:
        build_library(load_spec(p), tmp_path / "lib")
    depth = workspace(model, grid=5).depth
    assert str(p) in str(exc.value) and f"max digging depth {depth:.2f} m" in str(exc.value)
    assert "looks like mm (0.8 m)" in str(exc.value)
    assert not (tmp_path / "lib").exists()


def test_spec_truck_on_the_machine_is_refused_before_planning(tmp_path, model):
    from excavator_pin.cycle import load_script
    from excavator_pin.truck import Truck, machine_footprint, placement_problems

    truck = load_script(model).truck
    foot = machine_footprint(model)
    assert placement_problems(Truck.from_dict({**truck, "distance": 2.0}), foot)  # the script checker's test
    assert not placement_problems(Truck.from_dict({**truck, "distance": 6.3}), foot)
    p = tmp_path / "spec.toml"
    p.write_text('modes = ["min-time-direct"]\n[grid]\ntruck_distance = [2.0, 6.3]\n')
    with pytest.raises(LibrarySpecError, match=r"\[grid\] truck_distance = 2 m, truck_swing = 1.5708 rad") as exc:
        build_library(load_spec(p), tmp_path / "lib")
    assert "the truck would stand on the machine" in str(exc.value) and str(p) in str(exc.value)
    assert not (tmp_path / "lib").exists()


def test_query_units(model, monkeypatch):
    with pytest.raises(LibraryError, match=r"dig_x = 7300: expected m, .*7300 looks like mm \(7.3 m\)"):
        check_query_units(model, {"dig_x": 7300.0, "truck_swing": 1.4})
    with pytest.raises(LibraryError, match=r"truck_swing = 80: .*looks like degrees \(80 deg = 1.3963 rad\)"):
        check_query_units(model, {"dig_x": 7.3, "truck_swing": 80.0})
    with pytest.raises(LibraryError, match=r"dig_depth = 700: .*looks like mm \(0.7 m\)"):
        check_query_units(model, {"dig_depth": 700.0})
    import excavator_pin.kinematics as kin

    def no_workspace(*a, **k):
        raise AssertionError("workspace computed for ordinary values")

    monkeypatch.setattr(kin, "workspace", no_workspace)
    check_query_units(model, {"dig_x": 7.3, "dig_depth": 0.7, "truck_swing": -1.4, "truck_distance": 6.1})
    check_query_units(model, {"dig_x": None, "dig_depth": None, "truck_swing": None, "truck_distance": None})


def _fit(fixed: dict, axes=(), lo=(), hi=(), inside=True):
    return SimpleNamespace(fixed=fixed, axes=list(axes), lo=np.array(lo), hi=np.array(hi), contains=lambda p: inside)


def test_outside_fit_counts_fixed_values_and_the_grade():
    g = _fit({"dig_depth": 0.0, "truck_distance": 6.3}, ["dig_x"], [7.0], [7.6])
    t = Task("min-time", 7.3, 0.0, 1.4, 6.3, "loam")
    assert not outside_fit(t, g, np.array([7.3]))
    assert outside_fit(Task("min-time", 7.3, 0.7, 1.4, 6.3, "loam"), g, np.array([7.3]))  # a grade it lacks
    assert outside_fit(Task("min-time", 7.3, 0.0, 1.4, 6.1, "loam"), g, np.array([7.3]))
    assert outside_fit(t, _fit(g.fixed, ["dig_x"], [7.0], [7.6], inside=False), np.array([7.9]))


def test_successful_values_leave_the_failed_plans_out():
    fits = {("min-time", "loam"): _fit({"truck_distance": 6.3}, ["dig_x"], [7.0], [7.6])}
    grid = {"truck_distance": [2.0, 6.3], "dig_x": [7.0, 7.6]}
    assert successful_values(fits, "min-time", "truck_distance", grid).endswith("truck_distance = 6.3 m only")
    assert "span dig_x 7 .. 7.6 m" in successful_values(fits, "min-time", "dig_x", grid)
    assert "no successful min-torque plan" in successful_values(fits, "min-torque", "dig_x", grid)
    assert "not fitted yet" in successful_values({}, "min-time", "dig_x", grid)


def test_fit_without_a_varying_parameter_warns(capsys):
    from excavator_pin.cli.library import _print_fit

    group = {"mode": "min-time", "soil": "loam", "plans": 1, "axes": [], "components": {"dig": 0}}
    _print_fit({"groups": [{**group, "leave_one_out": {}}]})
    out = capsys.readouterr()
    assert "1 plan over no parameter" in out.out
    assert "warning: the min-time / loam fit has no varying parameter (1 plan)" in out.err


@pytest.fixture(scope="module")
def small_library(tmp_path_factory):
    """A two-plan library built by the CLI (dig_x 7.3, 7.6; min-time-direct)."""
    d = tmp_path_factory.mktemp("rangeslib")
    spec = d / "spec.toml"
    spec.write_text('modes = ["min-time-direct"]\n[grid]\ndig_x = [7.3, 7.6]\n')
    lib = d / "lib"
    p = subprocess.run(
        _cli("library", "build", str(spec), "--out", str(lib), "--workers", "1"),
        capture_output=True,
        text=True,
        timeout=600,
    )
    return {"dir": d, "lib": lib, "build": p}


def test_cli_build_and_query_summaries(small_library):
    b = small_library["build"]
    assert b.returncode == 0, b.stderr
    assert "a 10,000-plan library" not in b.stdout  # from 2 plans: no projection
    assert "no 10,000-plan cost projection" in b.stdout or "no per-plan time" in b.stdout, b.stdout
    lib, d = small_library["lib"], small_library["dir"]
    q = subprocess.run(
        _cli("library", "query", str(lib), "--dig-x", "7300", "--out", str(d / "q0")),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert q.returncode == 2 and "--dig-x: dig_x = 7300" in q.stderr and "looks like mm" in q.stderr
    assert "Traceback" not in q.stderr and "hull" not in q.stderr
    q = subprocess.run(
        _cli("library", "query", str(lib), "--dig-x", "7.45", "--retime", "--out", str(d / "q1"), "--no-figures"),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert q.returncode in (0, 1), q.stderr
    assert "generated; generated" not in q.stdout and "  generated in " in q.stdout
    assert q.returncode == 0 and "  energy: engine " in q.stdout, q.stdout  # retimed to hold every limit
    saved = json.loads((d / "q1" / "result.json").read_text())
    assert saved["energy"]["engine"] > 0
    q = subprocess.run(
        _cli(
            "library",
            "query",
            str(lib),
            "--dig-x",
            "7.3",
            "--dig-depth",
            "0.7",
            "--extrapolate",
            "--out",
            str(d / "q2"),
            "--no-figures",
        ),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert q.returncode in (0, 1), q.stderr
    assert "  extrapolated: the task lies outside the library's successful plans" in q.stdout
    assert json.loads((d / "q2" / "result.json").read_text())["provenance"]["library"]["extrapolated"] is True
