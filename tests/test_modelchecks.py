"""The model files' checks that need no geometry, called directly on tables (load_model's cases: test_model.py)."""

from __future__ import annotations

from pathlib import Path

import pinocchio as pin
import pytest

import excavator_pin as ep
from excavator_pin.modelchecks import check_hydraulics, check_loop_keys, check_machine_keys, check_topology, read_roles
from excavator_pin.modelformat import TOPOLOGY
from excavator_pin.specs import HydraulicsSpec

M, L = Path("m/machine.toml"), Path("m/loops.toml")


def test_machine_keys_name_table_key_and_known_keys():
    check_machine_keys(M, {"machine": {"name": "x"}, "cylinder": [{"name": "boom", "bore": 0.1}]})
    with pytest.raises(ep.ModelError, match=r"m/machine\.toml: \[\[cylinder\]\] 1 \('boom'\): unknown keys \['bor'\]"):
        check_machine_keys(M, {"cylinder": [{"name": "boom", "bor": 0.1}]})
    with pytest.raises(ep.ModelError, match=r"unknown tables \['dig'\] .*this is a motion script"):
        check_machine_keys(M, {"dig": {}})
    with pytest.raises(ep.ModelError, match=r"swing must be a table \[swing\]"):
        check_machine_keys(M, {"swing": 3})


def test_loop_keys():
    check_loop_keys(L, {"closure": {"plane_link": "u"}, "loop": [{"name": "a", "link_a": "x"}]})
    with pytest.raises(ep.ModelError, match=r"\[\[loop\]\] 1 \('a'\): unknown keys \['point_c'\]"):
        check_loop_keys(L, {"loop": [{"name": "a", "point_c": [0, 0, 0]}]})
    with pytest.raises(ep.ModelError, match=r"loop must be an array of tables"):
        check_loop_keys(L, {"loop": {"name": "a"}})


def test_hydraulic_figures_that_contradict_each_other():
    ok = HydraulicsSpec(3e7, 2, 4e-3, 8e-3, 1.35e5, 1.5e5)
    check_hydraulics(M, ok)
    with pytest.raises(ep.ModelError, match=r"max_total_flow.*more than the pumps deliver .*= 0\.008 m3/s"):
        check_hydraulics(M, HydraulicsSpec(3e7, 2, 4e-3, 8.1e-3, 1.35e5, 1.5e5))
    with pytest.raises(ep.ModelError, match=r"power_limit.*more than the engine's 150000 W"):
        check_hydraulics(M, HydraulicsSpec(3e7, 2, 4e-3, 8e-3, 1.51e5, 1.5e5))
    check_hydraulics(M, HydraulicsSpec(3e7, 2, 4e-3, 8e-3, 1.51e5, 0.0))  # no engine figure: nothing to compare


def test_roles_default_to_their_names_and_refuse_a_name_twice():
    roles = read_roles(M, {}, L)
    assert roles == {r: r for r in TOPOLOGY}
    roles = read_roles(M, {"roles": {"swing": "slew", "tip_frame": "teeth"}}, L)
    assert roles["swing"] == "slew" and roles["tip_frame"] == "teeth" and roles["boom_pivot"] == "boom_pivot"
    with pytest.raises(ep.ModelError, match=r"'boom_pivot' is given two roles"):
        read_roles(M, {"roles": {"arm_pivot": "boom_pivot"}}, L)
    with pytest.raises(ep.ModelError, match=r"\[roles\] field 'swing': expected a name"):
        read_roles(M, {"roles": {"swing": 3}}, L)


def test_topology_of_the_shipped_urdf_and_of_a_wrong_tree():
    model = ep.load_model()
    roles = {r: r for r in TOPOLOGY}
    check_topology(model.urdf_path, M, model.pin_model, roles)
    # an independent tree: the bucket pivot hung from the boom pivot instead of the arm pivot
    wrong = pin.Model()
    ids = {}
    for role, parent in TOPOLOGY.items():
        if role == "bucket_pivot":
            parent = "boom_pivot"
        ids[role] = wrong.addJoint(ids.get(parent, 0), pin.JointModelRY(), pin.SE3.Identity(), role)
    with pytest.raises(
        ep.ModelError, match=r"'bucket_pivot' hangs from joint 'boom_pivot', expected joint 'arm_pivot'"
    ):
        check_topology(Path("x.urdf"), M, wrong, roles)
    with pytest.raises(ep.ModelError, match=r"joints 'slew' \(role swing\) .* are missing"):
        check_topology(Path("x.urdf"), M, wrong, {**roles, "swing": "slew"})


def test_a_machine_sheet_given_as_a_model_says_build_model(tmp_path):
    sheet = {"machine": {"name": "x"}, "working_range": {}, "cylinders": {}, "hydraulics": {}}
    with pytest.raises(ep.ModelError, match=r"this is a machine sheet: .*excavator-pin build-model .*s\.toml --out"):
        check_machine_keys(tmp_path / "s.toml", sheet)
