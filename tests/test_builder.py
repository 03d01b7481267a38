"""build-model: sheets across the size range to planned models; the shipped model from its sheet; bad sheets."""

from __future__ import annotations

import math
import shutil
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import excavator_pin as ep
from excavator_pin.builder import BuildError, build_model, reach_at_ground
from excavator_pin.frontdesign import design_linkage
from excavator_pin.linkage import REFERENCE
from excavator_pin.sheet import read_sheet

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
SHEETS = ROOT / "docs" / "sheets"
SHIPPED = ROOT / "models" / "excavator_30t"
SIZES = ("excavator_3t", "excavator_8t", "excavator_20t", "excavator_50t")


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict:
    """Each example sheet built once: name -> (report, folder)."""
    out = {}
    for name in SIZES:
        folder = tmp_path_factory.mktemp(name) / name
        out[name] = (build_model(SHEETS / f"{name}.toml", folder), folder)
    return out


def _sheet_dict(path: Path) -> dict:
    return tomllib.loads(path.read_text())


# ---- the size range --------------------------------------------------------
@pytest.mark.parametrize("name", SIZES)
def test_sheet_builds_a_model_meeting_its_figures(built, name):
    report, folder = built[name]
    sheet = read_sheet(SHEETS / f"{name}.toml")
    model = ep.load_model(folder)
    # the working range and mass, recomputed here from the loaded model (Pinocchio)
    ws = ep.workspace(model)
    reach = reach_at_ground(model) if sheet.reach_at_ground else ws.reach
    got = np.array([reach, ws.depth, ws.cutting_height, ws.dump_height])
    np.testing.assert_array_less(np.abs(got / sheet.targets - 1.0), 0.01)
    pm = model.pin_model
    total = pin.computeTotalMass(pm) + pm.inertias[0].mass  # the fixed undercarriage sits in the universe
    assert abs(total / sheet.operating_mass - 1.0) < 0.005
    assert report.ok and not report.forced
    assert report.build_time_s > 0.0  # the build time is measured in benchmarks/bench_models.py
    for k, v in report.errors_pct.items():
        assert v == pytest.approx(100 * (report.achieved[k] / report.asked[k] - 1))
    # the joint names the loader requires, the sheet's cylinders and hydraulics
    assert model.actuated_joints == ("swing", "boom_cylinder", "arm_cylinder", "bucket_cylinder")
    for c in model.cylinders:
        s = sheet.cylinders[c.name]
        assert c.count == s["count"] and c.bore == s["bore"] and c.rod == s["rod"]
        assert 1.2 < c.length_max / c.length_min <= 1.8
    assert model.hydraulics.relief_pressure == sheet.hydraulics["relief_pressure"]
    assert model.swing.max_speed == sheet.swing["speed"] and model.swing.max_torque == sheet.swing["torque"]
    assert model.bucket.capacity == sheet.bucket["capacity"]
    # design checks computed, finite, in the report and the README
    d = report.design
    assert d is not None and len(d.holding) == 3 and len(d.transmission) == 6
    assert all(math.isfinite(h.ratio) and h.needed > 0 for h in d.holding)
    assert d.bucket_digging_force > 0 and d.arm_crowd_force > 0
    readme = (folder / "README.md").read_text()
    assert "## Design checks" in readme and "max_digging_depth" in readme
    assert "| A (upper frame) |" in readme
    # every machine.toml value names its source
    for line in (folder / "machine.toml").read_text().splitlines():
        if line.startswith(("relief_pressure", "pump_flow", "length_min", "power_limit", "soil_density")):
            assert "[sheet" in line or "[rule]" in line or "[fit]" in line, line
    # the draft cycle loads (reachable poses, truck clear of the machine, dump over the box)
    ep.load_script(model, folder / "cycle.toml")


@pytest.mark.parametrize("name", ["excavator_3t", "excavator_50t"])
def test_draft_cycle_plans(built, name):
    _, folder = built[name]
    model = ep.load_model(folder)
    result = ep.plan_cycle(model, folder / "cycle.toml", mode="min-torque")
    assert result.success, [p.message for p in result.phases]


def test_masses_scale_with_size(built):
    masses = {n: ep.load_model(f)._extra["link_masses"] for n, (_, f) in built.items()}
    boom = [masses[n]["boom"] for n in SIZES]
    assert boom == sorted(boom)
    for n in SIZES:
        front = sum(v for k, v in masses[n].items() if k not in ("undercarriage", "upper_structure"))
        assert 0.1 < front / sum(masses[n].values()) < 0.4


# ---- the shipped model is the tool's output ---------------------------------
def test_shipped_model_is_regenerated_from_its_sheet(tmp_path):
    out = tmp_path / "excavator_30t"
    report = build_model(SHIPPED / "sheet.toml", out)
    for name in ("excavator.urdf", "loops.toml", "machine.toml"):
        assert (out / name).read_text() == (SHIPPED / name).read_text(), name
    assert report.ok
    assert report.forces["bucket_digging_force"][1] == pytest.approx(180.5e3, rel=2e-3)
    # the design sheet, an independent record of the same machine: pins, strokes, masses
    js = __import__("json").loads((SHIPPED / "design_sheet.json").read_text())
    model = ep.load_model(out)
    g = model.geometry
    np.testing.assert_allclose(g.A, js["pins"]["U"]["A_boom_foot"], atol=1e-12)
    np.testing.assert_allclose(g.E, js["pins"]["boom"]["E_boom_cyl_rod"], atol=1e-12)
    np.testing.assert_allclose(g.G_b, js["pins"]["bucket"]["G_H_link_pin"], atol=1e-12)
    np.testing.assert_allclose(
        model.stroke_limits[:, 1], [js["cylinders"][c]["stroke"] for c in ("boom", "arm", "bucket")]
    )
    lm = model._extra["link_masses"]
    assert lm["boom"] == js["masses"]["boom"]["m"] and lm["upper_structure"] == js["masses"]["upper_total"]["m"]
    assert model.total_mass == js["mass_total"]


def test_rules_are_anchored_on_the_30t_machine():
    """The 30 t sheet without [pins] designs (nearly) the shipped linkage: the rules scale from it."""
    raw = _sheet_dict(SHIPPED / "sheet.toml")
    for k in ("pins", "masses", "forces"):
        raw.pop(k)
    d = design_linkage(read_sheet(raw))
    for k in ("A", "D", "E", "P", "Q", "U", "F", "T", "G"):
        np.testing.assert_allclose(getattr(d.linkage, k), getattr(REFERENCE, k), atol=0.01, err_msg=k)
    np.testing.assert_allclose(d.linkage.lengths, REFERENCE.lengths, atol=0.005)
    np.testing.assert_allclose(d.figures.as_array(), read_sheet(raw).targets, rtol=1e-4)


def test_partial_pins_are_kept_and_the_rest_fitted(tmp_path):
    raw = _sheet_dict(SHEETS / "excavator_20t.toml")
    raw["pins"] = {"A": [0.3, 1.8], "arm_cylinder": [2.3, 3.9]}
    d = design_linkage(read_sheet(raw))
    np.testing.assert_array_equal(d.linkage.A, [0.3, 1.8])
    np.testing.assert_array_equal(d.linkage.lengths[1], [2.3, 3.9])
    assert set(d.fitted) == {"R", "theta_lo", "theta_hi", "bucket_centre"}
    assert d.sources["xA"] == d.sources["arm_centre"] == "sheet [pins]"
    sheet = read_sheet(raw)
    np.testing.assert_array_less(np.abs(d.figures.as_array(sheet.reach_at_ground) / sheet.targets - 1), 0.01)


# ---- figures that cannot be met -----------------------------------------------
def test_unmet_figures_are_named_and_need_force(tmp_path):
    raw = _sheet_dict(SHIPPED / "sheet.toml")  # [pins] fixes the linkage: nothing to fit
    raw["working_range"]["max_digging_reach"] = 10.9
    out = tmp_path / "m"
    with pytest.raises(
        BuildError, match=r"max_digging_reach: the model gives 10\.463 m, the sheet 10\.900 m \(-4\.01 %"
    ):
        build_model(raw, out)
    assert not out.exists()
    report = build_model(raw, out, force=True)
    assert report.forced and not report.ok
    assert any("max_digging_reach" in w for w in report.warnings)
    assert ep.load_model(out).name == "excavator_30t"


def test_existing_cycle_is_kept(tmp_path):
    out = tmp_path / "m"
    out.mkdir()
    shutil.copy(SHIPPED / "cycle.toml", out / "cycle.toml")  # the 30 t cycle does not fit a 20 t machine
    report = build_model(SHEETS / "excavator_20t.toml", out)
    assert (out / "cycle.toml").read_text() == (SHIPPED / "cycle.toml").read_text()
    assert (out / "cycle.draft.toml").is_file()
    assert any("kept cycle.toml does not load" in w for w in report.warnings)
    assert report.script == "cycle.draft.toml"  # what to plan with (the CLI's "next:" hint)
    ep.load_script(ep.load_model(out), out / "cycle.draft.toml")


def test_a_model_of_another_machine_is_replaced_only_with_force(built, tmp_path):
    """build-model --out on a folder holding another machine's model refuses (like import), naming both."""
    _, folder = built["excavator_3t"]
    out = tmp_path / "m"
    shutil.copytree(folder, out)
    before = (out / "machine.toml").read_text()
    with pytest.raises(BuildError, match=r"holds the model of another machine \('excavator_3t'\), not 'excavator_8t'"):
        build_model(SHEETS / "excavator_8t.toml", out)
    assert (out / "machine.toml").read_text() == before
    report = build_model(SHEETS / "excavator_8t.toml", out, force=True)
    assert ep.load_model(out).name == "excavator_8t"
    # the 3 t draft cycle was kept: the 8 t plans with its new draft if the old one does not load
    assert report.script in ("cycle.toml", "cycle.draft.toml")
    assert (report.script == "cycle.draft.toml") == (out / "cycle.draft.toml").is_file()
    # the same machine again: no force needed
    build_model(SHEETS / "excavator_8t.toml", out)


def test_report_serialises(built):
    report, _ = built["excavator_8t"]
    from excavator_pin.outputs import dumps

    text = dumps(report.to_dict())
    assert '"errors_pct"' in text and '"design"' in text and "NaN" not in text
    lines = report.lines()
    assert lines[0].startswith("built excavator_8t") and any("holding" in ln for ln in lines)


def test_generated_urdf_uses_the_loader_topology(built):
    _, folder = built["excavator_3t"]
    root = ET.parse(folder / "excavator.urdf").getroot()
    joints = {j.get("name") for j in root.findall("joint")}
    from excavator_pin.model import TOPOLOGY

    assert set(TOPOLOGY) <= joints
    assert root.get("name") == "excavator_3t"
    assert joints == set(TOPOLOGY) | {"bucket_tip_fixed"}


# ---- a designed model that does not load: told in the sheet's terms -------------------------------------
@pytest.mark.parametrize(
    ("append", "replace", "pattern"),
    [
        (
            '\n[circuit]\nmodel = "circuit"\nengine_speed = { power = 2100 }\n',
            None,
            r": \[circuit\] field 'engine_speed'\.power: expected a number in 50 \.\. 500 rad/s, got 2100; "
            r"2100 looks like rpm: give 219\.911 rad/s$",
        ),
        (
            '\n[circuit]\nmodel = "circuit"\nspool_flow = { boom_raise = 340 }\n',
            None,
            r": \[circuit\] field 'spool_flow\.boom_raise': expected a number in 1e-06 \.\. 1 m\^3/s, got 340; "
            r"340 looks like L/min: give 0\.00566667 m\^3/s$",
        ),
        (
            "",
            ("torque = 74.0e3", "torque = 5000.0"),
            r": machine.toml \[swing\] relief_pressure is derived by the rule 'the torque at 92 % efficiency' from "
            r"\[swing\] torque = 5000, \[swing\] speed = 1\.1833, \[hydraulics\] pump_flow = 0\.003575: "
            r"1\.89355e\+06 Pa",
        ),
    ],
)
def test_a_model_that_does_not_load_names_the_sheet_figure(tmp_path, append, replace, pattern):
    """Not the temporary .build-xxxx/machine.toml: the sheet, its table and key, with the unit hint; a derived
    value names the sheet figures it follows from."""
    text = (SHEETS / "excavator_20t.toml").read_text()
    if replace:
        assert replace[0] in text
        text = text.replace(replace[0], replace[1], 1)
    path = tmp_path / "s.toml"
    path.write_text(text + append)
    with pytest.raises(BuildError, match=pattern) as exc:
        build_model(path, tmp_path / "m")
    msg = str(exc.value)
    assert msg.startswith(f"{path}: ") and ".build-" not in msg and "\n" not in msg
    assert not (tmp_path / "m").exists()


def test_circuit_without_calibration_warns(tmp_path):
    text = (SHEETS / "excavator_8t.toml").read_text()
    (tmp_path / "s.toml").write_text(text + '\n[circuit]\nmodel = "circuit"\n')
    report = build_model(tmp_path / "s.toml", tmp_path / "m")
    assert any('[circuit] model = "circuit" and no other key' in w and "not calibrated" in w for w in report.warnings)
