"""Model loading: structure of the default machine and every bad-input case."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import excavator_pin as ep


def test_default_model_structure(model):
    assert model.nq == model.nv == 12
    assert model.na == 4
    assert len(model.loops) == 4 and model.nc == 8
    assert model.actuated_joints == ("swing", "boom_cylinder", "arm_cylinder", "bucket_cylinder")
    assert abs(model.total_mass - 29300.0) < 1e-6
    # Pinocchio puts the fixed undercarriage into the universe inertia
    pm = model.pin_model
    assert abs(pin.computeTotalMass(pm) + pm.inertias[0].mass - 29300.0) < 1e-6
    assert model.stroke_limits.shape == (3, 2)
    np.testing.assert_allclose(model.stroke_limits[:, 1], [1.453, 1.746, 1.251], atol=1e-9)


def test_hydraulics_spec(model):
    h = model.hydraulics
    assert h.relief_pressure == pytest.approx(34.3e6)
    assert h.max_total_flow == pytest.approx(2 * 240 / 60e3)
    boom = model.cylinder("boom")
    assert boom.count == 2
    assert boom.head_area == pytest.approx(2 * np.pi * 0.14**2 / 4, rel=1e-6)
    # push force at relief ~ 1056 kN (design sheet)
    assert boom.head_area * h.relief_pressure == pytest.approx(1056e3, rel=2e-3)
    assert model.swing.max_speed == pytest.approx(10.01 * 2 * np.pi / 60, rel=1e-3)
    assert model.bucket.outline.shape == (8, 2)


def test_loop_constraint_models(model):
    cms = model.loop_constraint_models()
    assert isinstance(cms, pin.StdVec_RigidConstraintModel)
    assert len(cms) == 4
    q = ep.close_loops(model, model.qa_mid)
    data = model.pin_model.createData()
    cds = pin.StdVec_RigidConstraintData()
    for cm in cms:
        cds.append(cm.createData())
    pin.computeJointJacobians(model.pin_model, data, q)
    for cm, cd in zip(cms, cds):
        cm.calc(model.pin_model, data, cd)
    J = pin.getConstraintsJacobian(model.pin_model, data, cms, cds)
    assert J.shape == (12, 12)
    # rank 8: the 4 out-of-plane rows are redundant for the planar linkage
    assert np.linalg.matrix_rank(J, tol=1e-9) == 8


# ---- bad input -----------------------------------------------------------
def _edit(path: Path, old: str, new: str, count: int = 1) -> None:
    text = path.read_text()
    assert old in text, f"test setup: {old!r} not in {path}"
    path.write_text(text.replace(old, new, count))


def _raises(folder: Path, *patterns: str) -> str:
    with pytest.raises(ep.ModelError) as info:
        ep.load_model(folder)
    msg = str(info.value)
    for p in patterns:
        assert re.search(p, msg), f"{p!r} not in {msg!r}"
    return msg


def test_loop_names_missing_link(model_copy):
    _edit(model_copy / "loops.toml", 'link_b = "boom"', 'link_b = "boom_typo"')
    _raises(model_copy, r"loops\.toml", "boom_typo", "not a link")


def test_actuated_joint_missing(model_copy):
    _edit(model_copy / "machine.toml", '"arm_cylinder", "bucket_cylinder"]', '"arm_cyl", "bucket_cylinder"]')
    _raises(model_copy, r"machine\.toml", "arm_cyl", "not a joint")


def test_wrong_constraint_count(model_copy):
    text = (model_copy / "loops.toml").read_text()
    cut = text.index("[[loop]]\n# H-link end")
    (model_copy / "loops.toml").write_text(text[:cut])
    _raises(model_copy, r"loops\.toml", "3 loops", "6 constraints", "leave 6 degrees of freedom", "4 actuated")


def test_non_positive_mass(model_copy):
    _edit(model_copy / "excavator.urdf", '<mass value="80"/>', '<mass value="-80"/>')
    _raises(model_copy, r"excavator\.urdf", "h_link", "positive")


def test_unphysical_inertia(model_copy):
    _edit(model_copy / "excavator.urdf", 'ixx="6" ixy="0" ixz="0" iyy="3"', 'ixx="60" ixy="0" ixz="0" iyy="3"')
    _raises(model_copy, "side_link", "triangle inequality")


def test_non_positive_area(model_copy):
    _edit(model_copy / "machine.toml", "head_area = 0.017671459", "head_area = 0.0")
    _raises(model_copy, r"machine\.toml", "cylinder 'arm'", "head_area", "positive")


def test_area_inconsistent_with_bore(model_copy):
    _edit(model_copy / "machine.toml", "head_area = 0.017671459", "head_area = 0.02")
    _raises(model_copy, "head_area", "disagrees")


def test_unreachable_stroke_range(model_copy):
    # lengthen the boom cylinder to 5.0 m in both files: the triangle A-D-E cannot close
    _edit(model_copy / "machine.toml", "length_max = 3.526", "length_max = 5.0")
    _edit(model_copy / "excavator.urdf", 'upper="1.453"', 'upper="2.927"')
    _raises(model_copy, "cannot be reached", "boom_cylinder", "A-D-E")


def test_urdf_stroke_limit_mismatch(model_copy):
    _edit(model_copy / "machine.toml", "length_max = 3.526", "length_max = 3.6")
    _raises(model_copy, r"excavator\.urdf", "boom_cylinder", "limits")


def test_dangling_link(model_copy):
    _edit(model_copy / "excavator.urdf", "</robot>", '  <link name="orphan"/>\n</robot>')
    _raises(model_copy, r"excavator\.urdf", "orphan", "not connected|root")


def test_joint_with_unknown_parent(model_copy):
    _edit(model_copy / "excavator.urdf", '<parent link="side_link"/>', '<parent link="nowhere"/>')
    _raises(model_copy, "h_link_pivot", "nowhere")


def test_invalid_toml(model_copy):
    _edit(model_copy / "machine.toml", "[hydraulics]", "[hydraulics")
    _raises(model_copy, r"machine\.toml", "invalid TOML")


def test_missing_field(model_copy):
    _edit(model_copy / "machine.toml", "relief_pressure = 34.3e6", "")
    _raises(model_copy, r"\[hydraulics\]", "relief_pressure", "missing")


def test_mass_disagrees_with_operating_mass(model_copy):
    _edit(model_copy / "machine.toml", "operating_mass = 29300.0", "operating_mass = 31000.0")
    _raises(model_copy, "29300.0 kg", "31000.0 kg")


def test_missing_file(tmp_path):
    with pytest.raises(ep.ModelError, match="no machine.toml in this folder"):
        ep.load_model(tmp_path)
    with pytest.raises(ep.ModelError, match="no-model: no such model folder or machine.toml"):
        ep.load_model(tmp_path / "no-model")


def test_shipped_models_load_by_name(tmp_path, monkeypatch):
    """A bare shipped name (no such path here) loads that shipped model's folder; an unknown name lists them."""
    from excavator_pin.model import shipped_model_names, shipped_model_path

    monkeypatch.chdir(tmp_path)
    names = shipped_model_names()
    assert {"excavator_30t", "excavator_20t", "excavator_8t"} <= set(names)
    m = ep.load_model("excavator_20t")
    ref = ep.load_model(shipped_model_path("excavator_20t"))
    assert m.name == ref.name and m.folder == ref.folder and m.folder.name == "excavator_20t"
    assert m.total_mass == pytest.approx(ref.total_mass, rel=0)
    with pytest.raises(ep.ModelError, match="shipped models, by name: .*excavator_8t"):
        ep.load_model("excavator_25t")
    # a path always wins: a folder of that name here is read, not the shipped model
    assert shipped_model_path("../excavator_20t") is None


def test_errors_share_one_family():
    for cls in (ep.ModelError, ep.LoopClosureError, ep.PoseError):
        assert issubclass(cls, ep.ExcavatorPinError)


@pytest.mark.parametrize(
    ("old", "new", "patterns"),
    [
        ("pump_flow = 4.0e-3", "pump_flow = 4.0e-3\npump_flw = 4.0e-3", [r"\[hydraulics\]", "pump_flw", "pump_flow"]),
        ('bucket_link = "bucket"', 'bucket_link = "bucket"\ntipframe = "x"', [r"\[machine\]", "tipframe", "tip_frame"]),
        ("capacity = 1.275", "capasity = 1.275\ncapacity = 1.275", [r"\[bucket\]", "capasity", "capacity"]),
        ("max_speed = 1.0482", "max_speed = 1.0482\nmax_sped = 1.0", [r"\[swing\]", "max_sped"]),
        ("bore = 0.150", "bore = 0.150\nbor = 0.150", [r"\[\[cylinder\]\] 2 \('arm'\)", "bor'", "length_min"]),
        ("[swing]", "[swnig]\nx = 1\n[swing]", [r"unknown tables \['swnig'\]", "hydraulics"]),
    ],
)
def test_unknown_machine_keys_are_refused(model_copy, old, new, patterns):
    """A typo in machine.toml is an error naming the file, the table, the key and the known keys."""
    _edit(model_copy / "machine.toml", old, new)
    _raises(model_copy, r"machine\.toml", "unknown", *patterns)


@pytest.mark.parametrize(
    ("old", "new", "patterns"),
    [
        (
            "relief_pressure = 34.3e6 ",
            "relief_pressure = 343 ",
            [r"\[hydraulics\]", "relief_pressure", "343 Pa", "bar"],
        ),
        ("relief_pressure = 34.3e6 ", "relief_pressure = 34.3 ", ["relief_pressure", "MPa"]),
        ("pump_flow = 4.0e-3", "pump_flow = 240", ["pump_flow", "L/min", "0.004 m3/s"]),
        ("power_limit = 135.0e3", "power_limit = 135", ["power_limit", "kW"]),
        ("max_speed = 1.0482", "max_speed = 10.01", [r"\[swing\]", "max_speed", "rpm", "1.048 rad/s"]),
        ("max_torque = 93.1e3", "max_torque = 93.1", ["max_torque", "kN m"]),
        ("length_min = 2.073", "length_min = 2073", [r"cylinder 'boom'", "length_min", "mm"]),
        ("capacity = 1.275 ", "capacity = 1275 ", [r"\[bucket\]", "'capacity'", "looks like L"]),
        ("soil_density = 1800.0", "soil_density = 1.8", ["soil_density", "t/m3"]),
    ],
)
def test_implausible_machine_figures_name_the_likely_unit(model_copy, old, new, patterns):
    """A figure outside the range of any excavator is refused, with the unit it was probably given in."""
    _edit(model_copy / "machine.toml", old, new)
    _raises(model_copy, r"machine\.toml", "range of any hydraulic excavator", *patterns)


@pytest.mark.parametrize(
    ("old", "new", "patterns"),
    [
        ("max_total_flow = 8.0e-3", "max_total_flow = 8.0e-2", ["max_total_flow", "more than the pumps deliver"]),
        ("power_limit = 135.0e3", "power_limit = 151.0e3", ["power_limit", "engine"]),
        ("struck_capacity = 0.907", "struck_capacity = 1.3", ["struck_capacity", "heaped capacity"]),
        ("inner_width = 1.22", "inner_width = 1.4", ["inner_width", "outside width"]),
    ],
)
def test_machine_figures_that_contradict_each_other(model_copy, old, new, patterns):
    _edit(model_copy / "machine.toml", old, new)
    _raises(model_copy, r"machine\.toml", *patterns)


def test_loops_toml_unknown_keys_and_mm_points(model_copy):
    loops = model_copy / "loops.toml"
    text = loops.read_text()
    _edit(loops, "point_a = [0, 0, 0]", "point_a = [0, 0, 0]\npoint_c = [0, 0, 0]")
    _raises(model_copy, r"loops\.toml", r"\[\[loop\]\] 1 \('boom_cylinder'\)", "unknown keys", "point_c")
    loops.write_text(text.replace("[closure]", "[closure]\nplane = 1", 1))
    _raises(model_copy, r"loops\.toml", r"\[closure\]", "plane'")
    loops.write_text(text.replace("point_b = [2.85, 0, 0.05]", "point_b = [2850, 0, 50]"))
    _raises(model_copy, r"loops\.toml", "boom_cylinder", "point_b", "mm given")


def test_urdf_link_without_joint_and_script_as_model(model_copy, tmp_path):
    urdf = model_copy / "excavator.urdf"
    text = urdf.read_text()
    joint = re.search(r'<joint name="arm_cylinder".*?</joint>\s*', text, re.S).group(0)
    urdf.write_text(text.replace(joint, ""))
    _raises(model_copy, "excavator.urdf", r"links \['arm_cylinder_rod'\] have no joint")
    with pytest.raises(ep.ModelError, match="this is a motion script: pass it as --script"):
        ep.load_model(model_copy / "cycle.toml")


def test_missing_loop_file_names_who_asked_for_it(model_copy):
    (model_copy / "loops.toml").unlink()
    _raises(model_copy, r"loops\.toml: loop file not found \(named by .*machine\.toml \[machine\] loops\)")


# ---- roles: any joint and frame names, one topology ---------------------------
def _rename_all(folder: Path) -> dict[str, str]:
    """Rename every joint and link of the model copy in ``folder`` and map them back with ``[roles]``."""
    urdf = folder / "excavator.urdf"
    text = urdf.read_text()
    joints = re.findall(r'<joint name="([^"]+)"', text)
    links = re.findall(r'<link name="([^"]+)"', text)
    text = re.sub(r'<joint name="([^"]+)"', r'<joint name="my_\1_j"', text)
    text = re.sub(r'<link name="([^"]+)"', r'<link name="my_\1_l"', text)
    text = re.sub(r'link="([^"]+)"', r'link="my_\1_l"', text)
    urdf.write_text(text)
    loops = (folder / "loops.toml").read_text()
    loops = re.sub(r'(link_[ab]) = "([^"]+)"', r'\1 = "my_\2_l"', loops)
    loops = loops.replace('plane_link = "upper_structure"\n', "")  # taken from [roles]
    (folder / "loops.toml").write_text(loops)
    machine = (folder / "machine.toml").read_text()
    for j in joints:
        machine = machine.replace(f'"{j}"', f'"my_{j}_j"')
    machine = re.sub(r"tip_frame = .*\n", "", machine)
    machine = re.sub(r"bucket_link = .*\n", "", machine)
    roles = {j: f"my_{j}_j" for j in joints if j in ep.model.TOPOLOGY}
    roles.update(tip_frame="my_bucket_tip_l", bucket_link="my_bucket_l", plane_link="my_upper_structure_l")
    machine += "\n[roles]\n" + "".join(f'{k} = "{v}"\n' for k, v in roles.items())
    (folder / "machine.toml").write_text(machine)
    assert len(links) == 14 and len(roles) == 15
    return roles


def test_renamed_model_gives_identical_results(model, model_copy, rng):
    roles = _rename_all(model_copy)
    other = ep.load_model(model_copy)
    assert other.roles == roles
    assert other.actuated_joints == tuple(
        roles[r] for r in ("swing", "boom_cylinder", "arm_cylinder", "bucket_cylinder")
    )
    lo, hi = model.qa_lower, model.qa_upper
    for _ in range(5):
        qa = lo + (hi - lo) * rng.uniform(0.05, 0.95, 4)
        dqa, ddqa = rng.normal(size=4), rng.normal(size=4)
        q, q2 = ep.close_loops(model, qa), ep.close_loops(other, qa)
        # the same joints in the same q order, under other names
        assert [other.pin_model.names[j] for j in range(1, 13)] == [
            roles.get(model.pin_model.names[j]) for j in range(1, 13)
        ]
        np.testing.assert_allclose(q2, q, atol=1e-12)
        np.testing.assert_allclose(ep.Phi(other, q2), ep.Phi(model, q), atol=1e-12)
        p1, p2 = ep.bucket_pose(model, qa), ep.bucket_pose(other, qa)
        np.testing.assert_allclose([p2.x, p2.z, p2.angle, p2.swing], [p1.x, p1.z, p1.angle, p1.swing], atol=1e-12)
        np.testing.assert_allclose(ep.joint_angles(other, q2), ep.joint_angles(model, q), atol=1e-12)
        r1 = ep.inverse_dynamics(model, qa, dqa, ddqa, payload=900.0, tip_force=np.array([-3e4, 1e4]))
        r2 = ep.inverse_dynamics(other, qa, dqa, ddqa, payload=900.0, tip_force=np.array([-3e4, 1e4]))
        np.testing.assert_allclose(r2.tau_a, r1.tau_a, rtol=1e-12, atol=1e-6)
        assert np.all(np.isfinite(r1.tau_a)) and np.linalg.norm(r1.tau_a) > 1e3


def test_roles_refuse_another_topology(model_copy):
    # hang the bucket cylinder's barrel from the boom pivot instead of the arm pivot
    urdf = model_copy / "excavator.urdf"
    text = urdf.read_text()
    start = text.index('<joint name="bucket_cylinder_pivot"')
    end = text.index("</joint>", start)
    block = re.sub(r'<parent link="[^"]+"', '<parent link="boom"', text[start:end])
    urdf.write_text(text[:start] + block + text[end:])
    _raises(
        model_copy,
        "not the backhoe topology",
        "'bucket_cylinder_pivot' hangs from joint 'boom_pivot'",
        "expected joint 'arm_pivot'",
    )


def test_roles_missing_joint_and_unknown_role(model_copy):
    machine = model_copy / "machine.toml"
    text = machine.read_text()
    machine.write_text(text + '\n[roles]\narm_pivot = "stick_pivot"\n')
    _raises(model_copy, r"'stick_pivot' \(role arm_pivot\)", "missing", r"\[roles\]")
    machine.write_text(text + '\n[roles]\nstick = "arm_pivot"\n')
    _raises(model_copy, r"\[roles\]", "unknown keys", "stick")
    machine.write_text(text + '\n[roles]\narm_pivot = "boom_pivot"\n')
    _raises(model_copy, "'boom_pivot' is given two roles")


# ---- conventions that used to load silently ----------------------------------------
def _edit_joint(folder: Path, joint: str, old: str, new: str) -> None:
    urdf = folder / "excavator.urdf"
    text = urdf.read_text()
    start = text.index(f'<joint name="{joint}"')
    end = text.index("</joint>", start)
    assert old in text[start:end], f"test setup: {old!r} not in joint {joint!r}"
    urdf.write_text(text[:start] + text[start:end].replace(old, new) + text[end:])


def test_swing_axis_not_vertical(model_copy):
    _edit_joint(model_copy, "swing", 'rpy="0 0 0"', 'rpy="0.05 0 0"')
    _raises(model_copy, r"excavator\.urdf", "joint 'swing'", "swing axis must be vertical", r"2\.865 deg")


def test_swing_above_ground_plane(model_copy):
    _edit_joint(model_copy, "swing", 'xyz="0 0 0"', 'xyz="0 0 1.2"')
    _raises(model_copy, "joint 'swing'", "ground plane", "within 1e-06 m", "z = 1.2 m")


def test_arm_not_in_declared_plane(model_copy):
    _edit_joint(model_copy, "boom_pivot", 'xyz="0.1 0 2.05"', 'xyz="0.1 0.3 2.05"')
    _raises(model_copy, "joint 'boom_pivot'", "x-z plane", "y = 0.3 m")


def test_bucket_frame_not_pointing_at_tip(model_copy):
    _edit_joint(model_copy, "bucket_tip_fixed", 'xyz="1.58 0 0"', 'xyz="1.5 0 0.5"')
    msg = _raises(model_copy, "bucket frame 'bucket'", "x axis must point at the tip", "'bucket_tip'")
    assert f"{np.degrees(np.arctan2(0.5, 1.5)):.3f} deg" in msg


def test_plane_axes_leave_constraints_void(model_copy):
    _edit(model_copy / "loops.toml", "plane_axes = [0, 2]", "plane_axes = [0, 1]")
    _raises(model_copy, r"loops\.toml", r"plane_axes \[0, 1\]", "void", r"\[0, 2\]")


def test_stroke_range_past_fourbar_toggle(model, model_copy):
    _edit(model_copy / "machine.toml", "length_max = 3.194", "length_max = 3.5")
    _edit_joint(model_copy, "bucket_cylinder", 'upper="1.251"', 'upper="1.557"')
    msg = _raises(model_copy, "'bucket'", "toggle at stroke", "line up")
    assert "limits" not in msg and "branches" not in msg  # not the bad-joint-limit message
    # independent route: the cylinder and the side link in line, L = |UF| + |FJ|
    g = model.geometry
    L = np.hypot(*(g.F - g.U)) + np.hypot(*g.J_side)
    assert f"toggle at stroke {L - 1.943:.4f} m" in msg
