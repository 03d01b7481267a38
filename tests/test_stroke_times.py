"""The no-load performance test through the circuit (excavator_pin.stroketimes) and its CLI."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from excavator_pin.circuitspec import circuit_spec
from excavator_pin.cli import main
from excavator_pin.errors import ExcavatorPinError
from excavator_pin.model import load_model
from excavator_pin.stroketimes import R300LC9S_BAND, STROKE_TESTS, _lowest_point, performance_postures, stroke_times


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def power(model):
    return stroke_times(model, "power")


def test_every_function_inside_the_published_band(power):
    """The calibration: the shipped 30 t machine in the Hyundai R300LC-9S P-mode band (README of the model)."""
    assert list(power) == list(STROKE_TESTS)
    for name, r in power.items():
        c, tol, _ = R300LC9S_BAND[name]
        assert abs(r.time - c) <= tol, f"{name}: {r.time:.2f} s outside {c} +- {tol} s"


def test_flow_limited_strokes_by_hand(model, power):
    """Bucket dump and swing run on one pump's spool: the peak rate is the spool flow over the area, and the time
    is the distance at that rate plus what the start from rest costs (less than the time to reach it)."""
    s = circuit_spec(model)
    dump = power["bucket_dump"]
    v = s.spool_flow["bucket_dump"] / model.cylinders[2].rod_area
    assert dump.peak_rate == pytest.approx(v, rel=2e-3)
    dist = abs(dump.end - dump.start)
    assert 0 < dump.time - dist / v < 0.1
    sw = power["swing_3rev"]
    w = s.spool_flow["swing"] * s.eta_motor / model.swing.volume_per_radian
    assert sw.peak_rate == pytest.approx(w, rel=2e-3)
    # accelerating at no more than the swing relief's torque over the swing inertia costs half the ramp time
    extra = sw.time - 6 * np.pi / w
    assert 0.3 < extra < 3.0


def test_economy_mode_is_slower_on_the_pump_limited_swing(model, power):
    eco = stroke_times(model, "economy")
    s = circuit_spec(model)
    assert eco["swing_3rev"].time > power["swing_3rev"].time
    w = s.pump_flow_max("economy") * s.eta_motor / model.swing.volume_per_radian
    assert eco["swing_3rev"].peak_rate == pytest.approx(w, rel=2e-3)
    for name in STROKE_TESTS:
        assert eco[name].time >= power[name].time - 1e-6


def test_table1_misses_the_band_where_the_issue_says(model):
    t1 = stroke_times(model, table1=True)
    assert t1["bucket_curl"].time > R300LC9S_BAND["bucket_curl"][0] + R300LC9S_BAND["bucket_curl"][1]
    assert t1["arm_out"].time < R300LC9S_BAND["arm_out"][0] - R300LC9S_BAND["arm_out"][1]


def test_postures(model):
    p = performance_postures(model)
    qa, start, _ = p["boom_raise"]
    q = qa.copy()
    q[1] = start
    assert _lowest_point(model, q) == pytest.approx(0.0, abs=1e-6)  # the bucket on the ground
    assert p["arm_in"][0][3] == pytest.approx(model.cylinders[2].stroke)  # bucket curled
    assert p["swing_3rev"][2] == pytest.approx(6 * np.pi)


def test_cli_json(power, capsys):
    """The tests' times stay numbers in s at the top level; unit, model, mode, hydraulics, limits and the band
    verdict (power mode) beside them."""
    assert main(["stroke-times", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(STROKE_TESTS) <= set(out)
    for name in STROKE_TESTS:
        assert out[name] == pytest.approx(power[name].time, rel=1e-12)
    assert out["unit"] == "s" and out["mode"] == "power" and out["model"] == "excavator_30t"
    assert out["hydraulics"] == "circuit"
    assert out["limited_by"] == {name: r.limit for name, r in power.items()}
    assert out["band"]["inside"] == dict.fromkeys(STROKE_TESTS, True)  # test_every_function_inside_the_published_band


def test_cli_table1_has_no_work_modes(model, capsys):
    """Table 1 is one set of limits: --table1 --mode economy is refused (it printed economy's engine speed over
    power mode's times); the library function refuses it too."""
    assert main(["stroke-times", "--table1", "--mode", "economy"]) == 2
    assert "no work modes" in capsys.readouterr().err
    with pytest.raises(ExcavatorPinError, match="no work modes"):
        stroke_times(model, "heavy", table1=True, steps=10)


def test_cli_other_modes_are_not_judged_against_the_p_mode_band(capsys):
    """The R300LC-9S band is published for P mode: economy gets no inside/OUTSIDE verdict, and says so."""
    assert main(["stroke-times", "--mode", "economy"]) == 0
    text = capsys.readouterr().out
    assert "OUTSIDE" not in text and "inside" not in text
    assert "no published band for this mode" in text
    assert main(["stroke-times", "--mode", "economy", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["mode"] == "economy" and out["band"] is None and isinstance(out["swing_3rev"], float)


def test_a_model_with_default_circuit_parameters_runs_the_test():
    """The 8 t model has no [circuit]: every test runs on the design-rule defaults (not calibrated)."""
    from pathlib import Path

    m = load_model(Path(__file__).resolve().parents[1] / "models" / "excavator_8t")
    r = stroke_times(m, steps=40)
    assert all(np.isfinite(x.time) and x.time > 0 for x in r.values())
    # flow-limited on one pump: the bucket dump's peak is the pump's rated flow over the annulus
    s = circuit_spec(m)
    assert r["bucket_dump"].peak_rate == pytest.approx(
        min(s.spool_flow["bucket_dump"], s.pump_flow_max("power")) / m.cylinders[2].rod_area, rel=5e-3
    )


def test_band_is_judged_only_for_a_calibrated_circuit(model, model_copy):
    """The band is chosen by the model's data: a 30 t class machine in power mode is shown the R300LC-9S
    band, judged only when its [circuit] calibrates the speeds (the shipped model); without [circuit] it
    is shown for reference, not judged; other modes and classes get no band."""
    from excavator_pin.model import default_model_path
    from excavator_pin.stroketimes import factory_band

    b = factory_band(model)
    assert b.band is R300LC9S_BAND and b.judged and b.note == ""
    assert factory_band(model, "economy").band is None
    assert factory_band(load_model(default_model_path().parent / "excavator_20t")).band is None
    path = model_copy / "machine.toml"
    text = path.read_text()
    bare = re.sub(r"^\[circuit\]\n(?:[^\[\n].*\n|\n)*", "", text, flags=re.M)
    assert "\n[circuit]\n" not in bare and "\n[swing]\n" in bare
    path.write_text(bare)
    b = factory_band(load_model(model_copy))
    assert b.band is R300LC9S_BAND and not b.judged and "no [circuit] calibration" in b.note
    path.write_text(bare + '\n[circuit]\nsharing = "priority"\n')
    assert not factory_band(load_model(model_copy)).judged  # no figure the speeds follow from


def test_cli_uncalibrated_model_is_not_judged(model_copy, capsys):
    """stroke-times on a 30 t class model without [circuit]: the band for reference, no inside/OUTSIDE."""
    path = model_copy / "machine.toml"
    path.write_text(re.sub(r"^\[circuit\]\n(?:[^\[\n].*\n|\n)*", "", path.read_text(), flags=re.M))
    assert main(["stroke-times", "--model", str(model_copy)]) == 0
    text = capsys.readouterr().out
    assert "OUTSIDE" not in text and " inside " not in text and "(reference)" in text
    assert "no [circuit] calibration" in text
    assert main(["stroke-times", "--model", str(model_copy), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["band"]["inside"] is None and "not judged" in out["band"]["note"]


def test_a_front_the_circuit_cannot_hold_says_so(tmp_path, capsys):
    """Boom cylinders far too small (bore 50 mm): the boom test posture cannot be held at rest. One line, exit
    2, naming the stroke in m, the limit and its ratio (the head pressure holding the front over the port
    relief, by hand from the inverse dynamics) and what to check."""
    from test_cycleholds import _weak_model

    from excavator_pin.dynamics import inverse_dynamics

    weak = _weak_model(tmp_path)
    with pytest.raises(ExcavatorPinError) as exc:
        stroke_times(weak, "power")
    msg = str(exc.value)
    m = re.search(r"stroke test boom_raise: the test posture at boom stroke ([0-9.]+) m cannot be held at rest", msg)
    assert m, msg
    assert "'boom head (port relief)' at" in msg and "cylinder bores" in msg
    ratio = float(re.search(r"at ([0-9.]+) x its limit", msg).group(1))
    qa = performance_postures(weak)["boom_raise"][0]
    qa = qa.copy()
    qa[1] = float(m.group(1))
    tau = inverse_dynamics(weak, qa, np.zeros(4), np.zeros(4)).tau_a
    by_hand = tau[1] / weak.cylinders[0].head_area / circuit_spec(weak).port_relief
    assert by_hand == pytest.approx(ratio, abs=0.02)
    assert main(["stroke-times", "--model", str(tmp_path / "weak")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
