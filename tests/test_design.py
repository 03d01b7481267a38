"""Design checks: against the design sheet's verified figures, virtual work, a denser search and closed-form toggles."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import excavator_pin as ep
from excavator_pin.design import design_checks
from excavator_pin.linkage import Linkage, bucket_angle
from excavator_pin.outputs import dumps


@pytest.fixture(scope="module")
def checks(model):
    return design_checks(model)


@pytest.fixture(scope="module")
def sheet_checks():
    return json.loads((ep.default_model_path() / "design_sheet.json").read_text())["checks"]["verify"]


def test_transmission_angles_match_the_design_sheet(checks, sheet_checks):
    """The sheet's closed-form figures [V] against ours from Pinocchio's forward kinematics."""
    got = {t.name: (t.min_deg, t.max_deg) for t in checks.transmission}
    for ours, theirs in (
        ("boom", "mu_boom_cyl"),
        ("arm", "mu_arm_cyl"),
        ("bucket_side", "mu_cyl_side"),
        ("side_h", "mu_side_H"),
        ("h_bucket", "mu_H_bkt"),
        ("bucket_h", "mu_cyl_H"),
    ):
        np.testing.assert_allclose(got[ours], sheet_checks[theirs], atol=0.06, err_msg=ours)
    boom = next(t for t in checks.transmission if t.name == "boom")
    assert not boom.ok and any("boom cylinder / lever A-E" in w for w in checks.warnings)
    assert all(t.ok for t in checks.transmission if t.name != "boom")
    # the four-bar's margin is its smallest dead-centre distance: side link / H-link at 23.9 deg
    assert checks.toggle.margin_deg == pytest.approx(sheet_checks["mu_side_H"][0], abs=0.06)


def test_forces_at_relief_match_the_design_sheet(checks, sheet_checks):
    assert checks.bucket_digging_force == pytest.approx(sheet_checks["dig_force_bucket_kN"] * 1e3, rel=1e-3)
    assert checks.arm_crowd_force == pytest.approx(sheet_checks["crowd_force_arm_kN"] * 1e3, rel=1e-3)


def _potential(model: ep.ExcavatorModel, strokes: np.ndarray, payload: float) -> float:
    """Potential energy (J) of the machine and a payload at the bucket's soil centroid (Pinocchio)."""
    q = ep.close_loops(model, np.concatenate([[0.0], strokes]))
    data = model.pin_model.createData()
    V = pin.computePotentialEnergy(model.pin_model, data, q)
    pin.framesForwardKinematics(model.pin_model, data, q)
    soil = data.oMf[model.bucket_frame].act(np.asarray(model.bucket.soil_centroid, float))
    return float(V + payload * 9.81 * soil[2])


def test_holding_forces_by_virtual_work(model, checks):
    """At rest the cylinder force is dV/ds (virtual work), by central differences of the potential energy."""
    assert checks.payload == pytest.approx(model.bucket.capacity * model.bucket.soil_density)
    h = 1e-6
    for i, hc in enumerate(checks.holding):
        s = np.array(hc.strokes)
        lo, hi = model.qa_lower[1:], model.qa_upper[1:]
        e = np.zeros(3)
        e[i] = h
        a, b = np.clip(s - e, lo, hi), np.clip(s + e, lo, hi)
        F = (_potential(model, b, checks.payload) - _potential(model, a, checks.payload)) / (b[i] - a[i])
        assert abs(F) == pytest.approx(hc.needed, rel=1e-5), hc.cylinder
        assert hc.direction == ("push" if F > 0 else "pull")
        cyl = model.cylinders[i]
        area = cyl.head_area if F > 0 else cyl.rod_area
        assert hc.available == pytest.approx(area * model.hydraulics.relief_pressure)


def test_holding_worst_point_beats_random_ones(model, checks, rng):
    lo, hi = model.qa_lower[1:], model.qa_upper[1:]
    S = lo + rng.random((300, 3)) * (hi - lo)
    qa = np.column_stack([np.zeros(len(S)), S])
    tr = ep.inverse_dynamics_trajectory(model, qa, np.zeros_like(qa), np.zeros_like(qa), payload=checks.payload)
    relief = model.hydraulics.relief_pressure
    for i, (hc, c) in enumerate(zip(checks.holding, model.cylinders)):
        F = tr.tau_a[:, 1 + i]
        ratio = np.where(F >= 0, F / (c.head_area * relief), -F / (c.rod_area * relief))
        assert ratio.max() <= hc.ratio + 1e-9, c.name


def test_weak_relief_is_flagged(model_copy):
    path = model_copy / "machine.toml"
    path.write_text(path.read_text().replace("relief_pressure = 34.3e6", "relief_pressure = 20.0e6", 1))
    model = ep.load_model(model_copy)
    d = design_checks(model, grid=5)
    arm = next(h for h in d.holding if h.cylinder == "arm")
    assert not arm.ok and arm.direction == "pull" and arm.ratio > 1
    assert arm.available == pytest.approx(model.cylinder("arm").rod_area * 20.0e6)
    msg = next(w for w in d.warnings if w.startswith("the arm cylinder cannot hold"))
    assert f"{arm.needed / 1e3:,.0f} kN pull needed" in msg and f"{arm.available / 1e3:,.0f} kN at relief" in msg
    assert any("CANNOT HOLD" in line for line in d.lines())
    # forces at relief scale with the pressure
    base = design_checks(ep.load_model(), grid=3)
    assert d.bucket_digging_force == pytest.approx(base.bucket_digging_force * 20.0 / 34.3, rel=1e-9)


def test_toggle_margins_against_the_closed_form_four_bar(model, checks):
    """The linkage module's own four-bar closes up to the margin past each stroke end and not beyond."""
    g = model.geometry
    c = model.cylinder("bucket")
    lk = Linkage(
        g.A, g.D, g.B, g.B, g.E, g.P, g.C, g.Q, g.U, g.F, g.T, g.G_b,
        float(np.hypot(*g.J_side)), float(np.hypot(*g.G_h)),
    )  # fmt: skip
    t = checks.toggle
    assert 0 < t.retract_margin < c.stroke and 0 < t.extend_margin < c.stroke
    for end, margin, sign in ((c.length_max, t.extend_margin, 1), (c.length_min, t.retract_margin, -1)):
        inside = end + sign * np.linspace(0.0, 0.98 * margin, 50)
        assert np.all(np.isfinite(bucket_angle(lk, inside)))
        beyond = bucket_angle(lk, np.array([end + sign * 1.02 * margin]))
        steps = np.diff(bucket_angle(lk, np.append(inside, end + sign * 1.02 * margin)))
        assert not np.isfinite(beyond[0]) or np.any(np.sign(steps) != np.sign(steps[0]))
    assert t.stroke == pytest.approx(c.stroke)


def test_toggle_check_follows_the_assembled_branch(model):
    """The margins' closed-form four-bar, on the branch read from the model at each stroke end, gives the pins
    J and G of Pinocchio's closed tree along the stroke; the other branch does not (it is a different linkage
    state, which the check must not follow)."""
    from excavator_pin.closure import close_loops
    from excavator_pin.design import _fourbar_branch, _fourbar_state, _points

    g, c = model.geometry, model.cylinder("bucket")
    lo, hi = float(model.qa_lower[3]), float(model.qa_upper[3])
    branch = _fourbar_branch(model, lo)
    assert branch == _fourbar_branch(model, hi)
    for s in np.linspace(lo, hi, 7):
        qa = model.qa_mid.copy()
        qa[3] = s
        p = _points(model, close_loops(model, qa))
        # the arm frame -> world (x, z): the rigid motion taking the arm's U, F, C to Pinocchio's (2-D Kabsch)
        src = np.array([g.U, g.F, g.C])
        dst = np.array([p["U"], p["F"], p["C"]])
        u, _, vt = np.linalg.svd((src - src.mean(0)).T @ (dst - dst.mean(0)))
        R = (u @ vt).T
        assert np.linalg.det(R) > 0

        def to_world(x, src=src, dst=dst, R=R):
            return (x - src.mean(0)) @ R.T + dst.mean(0)

        _, _, J, G = _fourbar_state(model, c.length_min + s - lo, branch)
        np.testing.assert_allclose(to_world(J[0]), p["J"], atol=1e-9)
        np.testing.assert_allclose(to_world(G[0]), p["G"], atol=1e-9)
        for other in ((-branch[0], branch[1]), (branch[0], -branch[1])):
            _, _, J2, G2 = _fourbar_state(model, c.length_min + s - lo, other)
            assert np.linalg.norm(to_world(J2[0]) - p["J"]) + np.linalg.norm(to_world(G2[0]) - p["G"]) > 1e-3


def test_report_is_json_and_text(checks):
    d = checks.to_dict()
    text = dumps(d)
    assert "NaN" not in text and "Infinity" not in text
    back = json.loads(text)
    assert {h["cylinder"] for h in back["holding"]} == {"boom", "arm", "bucket"}
    assert back["holding"][0]["ok"] is True and back["transmission"][0]["ok"] is False
    lines = checks.lines()
    assert lines[0].startswith("design checks (full bucket 2,295 kg, relief 34.3 MPa)")
    assert sum(ln.strip().startswith("holding") for ln in lines) == 3
    assert any("bucket digging 180.5 kN, arm crowd 134.1 kN" in ln for ln in lines)
    assert math.isfinite(checks.toggle.extend_margin)


# --------------------------------------------------------------------------
# Imported models keep their own joint names: the checks resolve them through [roles]
# --------------------------------------------------------------------------
def _renamed_urdf(model, folder):
    """The shipped URDF with every link and joint renamed u_*, and its role map (cut-open loops listed)."""
    import re

    data = Path(__file__).parent / "data"
    src = (model.folder / "excavator.urdf").read_text()
    names = {n: f"u_{n}" for n in re.findall(r'<(?:link|joint) name="([^"]+)"', src)}
    (folder / "mine.urdf").write_text(
        re.sub(r'(name|link)="([^"]+)"', lambda mt: f'{mt[1]}="{names.get(mt[2], mt[2])}"', src)
    )
    roles = (data / "excavator_mjcf_roles.toml").read_text().replace('site = "teeth"', 'frame = "u_bucket_tip"')
    for r in ep.model.TOPOLOGY:
        roles = re.sub(rf'^{r} = "[^"]+"', f'{r} = "u_{r}"', roles, flags=re.M)
    for lp in model.loops:
        roles += (
            f'\n[[loop]]\nlink_a = "u_{lp.link_a}"\npoint_a = {lp.point_a.tolist()}\n'
            f'link_b = "u_{lp.link_b}"\npoint_b = {lp.point_b.tolist()}\n'
        )
    (folder / "roles.toml").write_text(roles)
    return folder / "mine.urdf", folder / "roles.toml"


@pytest.mark.parametrize("kind", ["mjcf", "urdf"])
def test_design_checks_on_an_imported_model(model, checks, tmp_path, kind):
    """An imported model (its own joint names, mapped in [roles]) gives the shipped model's checks."""
    from excavator_pin.importers import import_model

    data = Path(__file__).parent / "data"
    if kind == "mjcf":
        src, roles = data / "excavator_mjcf.xml", data / "excavator_mjcf_roles.toml"
    else:
        src, roles = _renamed_urdf(model, tmp_path)
    import_model(src, roles, tmp_path / "imp")
    imp = ep.load_model(tmp_path / "imp")
    assert imp.joint_name("boom_pivot") != "boom_pivot"  # the user's names, not ours
    d = design_checks(imp)
    for a, b in zip(d.transmission, checks.transmission):
        assert a.name == b.name
        assert a.min_deg == pytest.approx(b.min_deg, abs=1e-6) and a.max_deg == pytest.approx(b.max_deg, abs=1e-6)
    for a, b in zip(d.holding, checks.holding):
        assert a.needed == pytest.approx(b.needed, rel=1e-4) and a.direction == b.direction
    assert d.toggle.margin_deg == pytest.approx(checks.toggle.margin_deg, abs=1e-6)
    assert d.bucket_digging_force == pytest.approx(checks.bucket_digging_force, rel=1e-6)
