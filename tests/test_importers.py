"""The importer: our MJCF excavator (tests/data, written from the shipped 30 t model) against MuJoCo itself.

The MuJoCo side never uses our closure or dynamics: its loops are closed by Gauss-Newton on MuJoCo's own
equality residuals (``efc_pos``) and Jacobian (``efc_J``), moving the passive joints by continuation from
the file's pose (qpos0) to the actuated values; static forces are MuJoCo's potential energy differentiated
along its closed chain (virtual work) and its ``mj_inverse`` projected on its own constraint null space;
kinetic energy is ``mj_energyVel``. Our side is the imported folder loaded by ``load_model``.
"""

from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import excavator_pin as ep
from excavator_pin.importers import ImporterError, import_model, read_roles

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DATA = Path(__file__).parent / "data"
MJCF, ROLES = DATA / "excavator_mjcf.xml", DATA / "excavator_mjcf_roles.toml"
ACT = ("swing", "boom_cylinder", "arm_cylinder", "bucket_cylinder")
#: test poses (swing rad, strokes m): corners and inside of the stroke box, several swing angles
QA = np.array(
    [
        [0.0, 0.70, 0.85, 0.60],
        [0.6, 0.05, 0.10, 0.05],
        [-1.2, 1.40, 1.70, 1.20],
        [2.5, 0.30, 1.50, 0.90],
        [-2.9, 1.20, 0.20, 0.30],
    ]
)


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    out = tmp_path_factory.mktemp("imp") / "excavator_mjcf"
    report = import_model(MJCF, ROLES, out)
    return report, ep.load_model(out)


@pytest.fixture(scope="module")
def mj():
    mujoco = pytest.importorskip("mujoco", reason="mujoco is not installed: the MuJoCo comparisons need it")
    m = mujoco.MjModel.from_xml_path(str(MJCF))
    m.opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    return mujoco, m


class MjChain:
    """MuJoCo's closed chain: qpos from actuated user values by Newton on MuJoCo's equality constraints."""

    def __init__(self, mujoco, m, report):
        self.mujoco, self.m, self.d = mujoco, m, mujoco.MjData(m)
        self.report = report
        jid = {r: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jm.user) for r, jm in report.joints.items()}
        self.qadr = {r: int(m.jnt_qposadr[j]) for r, j in jid.items()}
        self.dadr = {r: int(m.jnt_dofadr[j]) for r, j in jid.items()}
        self.passive = [self.dadr[r] for r in report.joints if r not in ACT]
        self.site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "teeth")

    def equality(self):
        d = self.d
        self.mujoco.mj_forward(self.m, d)
        rows = d.efc_type == self.mujoco.mjtConstraint.mjCNSTR_EQUALITY
        return d.efc_pos[rows].copy(), d.efc_J.reshape(d.nefc, self.m.nv)[rows].copy()

    def close(self, qa: np.ndarray, steps: int = 12) -> np.ndarray:
        """Set the actuated joints to our qa (via the report's map) and close MuJoCo's loops; returns qpos."""
        d = self.d
        d.qpos[:] = self.m.qpos0
        d.qvel[:] = 0
        start = {r: d.qpos[self.qadr[r]] for r in ACT}
        target = self.report.to_user(dict(zip(ACT, qa)))
        for t in np.linspace(0, 1, steps + 1)[1:]:
            for r in ACT:
                d.qpos[self.qadr[r]] = (1 - t) * start[r] + t * target[self.report.joints[r].user]
            for _ in range(30):
                res, J = self.equality()
                if np.abs(res).max() < 1e-13:
                    break
                d.qpos[self.passive] -= np.linalg.lstsq(J[:, self.passive], res, rcond=None)[0]
        res, _ = self.equality()
        assert np.abs(res).max() < 1e-11
        return d.qpos.copy()

    def potential(self, qa: np.ndarray) -> float:
        self.close(qa)
        return float(self.d.energy[0])


def ours_q(model, report, qpos_user: dict) -> np.ndarray:
    q = np.zeros(model.nq)
    for r, v in report.to_ours(qpos_user).items():
        q[model.joint_index(r)] = v
    return q


# --------------------------------------------------------------------------
# The imported folder
# --------------------------------------------------------------------------
def test_import_writes_the_folder_and_reports_the_corrections(imported, tmp_path):
    report, model = imported
    out = Path(report.out)
    assert sorted(p.name for p in out.iterdir() if p.name != ".excavator-pin") == sorted(report.files)
    assert model.total_mass == pytest.approx(29300.0, abs=1e-6)
    text = " ".join(report.notes)
    for what in ("dump_truck", "Pinocchio's parser reads range", "pose of the top body 'carrier'", "site 'teeth'"):
        assert what in text
    # the coordinate map of the generator's conventions: qpos = pin-to-pin length, stroke, reversed displacement
    assert report.joints["boom_cylinder"].scale == 1 and report.joints["boom_cylinder"].offset == pytest.approx(-2.073)
    assert report.joints["arm_cylinder"].offset == pytest.approx(0, abs=1e-12)
    assert report.joints["bucket_cylinder"].scale == -1
    assert report.joints["boom_pivot"].scale == -1  # the file's boom hinge turns about +y of ours
    np.testing.assert_allclose(report.world_from_root[:3, 3], [5.0, -3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(report.qa_file, [0.0, 0.70, 0.85, 0.60], atol=1e-12)


def test_the_import_keeps_your_joint_names(imported):
    """excavator.urdf names the joints as the file does; machine.toml's [roles] says which role each plays."""
    report, imp = imported
    roles = read_roles(ROLES)
    names = {imp.pin_model.names[j] for j in range(1, imp.pin_model.njoints)}
    assert names == set(roles.joints.values())  # slew, boom_hinge, ... (none of our role names)
    assert imp.actuated_joints == ("slew", "boom_ram_slide", "stick_ram_slide", "bucket_ram_slide")
    machine = tomllib.loads((Path(report.out) / "machine.toml").read_text())
    assert machine["roles"] == roles.joints
    assert machine["swing"]["joint"] == "slew" and machine["cylinder"][1]["joint"] == "stick_ram_slide"
    for r in ep.model.TOPOLOGY:
        assert imp.joint_name(r) == roles.joints[r] == report.joints[r].user


def test_import_reproduces_the_shipped_model(imported, model):
    """The MJCF was written from the shipped model: the import gives back its frames, inertias and forces."""
    _, imp = imported
    for j in range(1, model.pin_model.njoints):
        name = model.pin_model.names[j]
        k = imp.pin_model.getJointId(imp.joint_name(name))  # the role's joint, under the file's own name
        assert model.pin_model.jointPlacements[j].isApprox(imp.pin_model.jointPlacements[k], 1e-9), name
        np.testing.assert_allclose(
            model.pin_model.inertias[j].toDynamicParameters(),
            imp.pin_model.inertias[k].toDynamicParameters(),
            atol=1e-6,
            err_msg=name,
        )
    for a, b in zip(model.loops, imp.loops):
        np.testing.assert_allclose(a.point_b, b.point_b, atol=1e-9)
    np.testing.assert_allclose(model.stroke_limits, imp.stroke_limits, atol=1e-9)
    for qa in QA:
        qa = np.clip(qa, imp.qa_lower, imp.qa_upper)
        ta = ep.inverse_dynamics(model, qa, np.full(4, 0.1), np.full(4, 0.2)).tau_a
        tb = ep.inverse_dynamics(imp, qa, np.full(4, 0.1), np.full(4, 0.2)).tau_a
        np.testing.assert_allclose(tb, ta, rtol=0, atol=1e-9 * np.abs(ta).max())


def test_generated_test_files_are_current():
    sys.path.insert(0, str(DATA))
    try:
        import make_excavator_mjcf as gen
    finally:
        sys.path.pop(0)
    xml, roles = gen.build()
    assert xml == MJCF.read_text(), "tests/data/excavator_mjcf.xml is stale: run tests/data/make_excavator_mjcf.py"
    assert roles == ROLES.read_text()


# --------------------------------------------------------------------------
# Against MuJoCo on the same file
# --------------------------------------------------------------------------
def test_tip_positions_and_joint_angles_match_mujoco(imported, mj):
    """Tip within 1e-9 m and every joint within 1e-9 rad/m: both close the loops to round-off (< 1e-12 m)."""
    report, model = imported
    mujoco, m = mj
    chain = MjChain(mujoco, m, report)
    H = report.world_from_root
    for qa in QA:
        qpos = chain.close(qa)
        user = {jm.user: qpos[chain.qadr[r]] for r, jm in report.joints.items()}
        q = ep.close_loops(model, qa)
        np.testing.assert_allclose(ours_q(model, report, user), q, rtol=0, atol=1e-9)
        tip = H[:3, :3] @ ep.tip_position(model, q) + H[:3, 3]
        np.testing.assert_allclose(tip, chain.d.site_xpos[chain.site], rtol=0, atol=1e-9)


def test_static_cylinder_forces_match_mujoco(imported, mj):
    """Holding forces: ours vs MuJoCo's potential energy by virtual work, and vs mj_inverse projected.

    Virtual work: the actuated forces that hold the chain still are F = dV/dqa along the closed chain
    (V MuJoCo's mj_energyPos at MuJoCo-closed poses), central differences with h = 1e-5 (m, rad): the
    truncation error is about h^2 F''' / 6 ~ 1e-4 N, round-off 1e-16 V / h ~ 1e-5 N, so 1e-3 N + 1e-7 F.
    mj_inverse at rest gives the tree's gravity forces; projected on the null space of MuJoCo's own
    constraint Jacobian (Phi^T qfrc_inverse, the constraint forces drop out) it must equal ours to 1e-7 F.
    """
    report, model = imported
    mujoco, m = mj
    chain = MjChain(mujoco, m, report)
    scale = np.array([report.joints[r].scale for r in ACT])
    h = 1e-5
    for qa in QA[1:]:
        ours = ep.inverse_dynamics(model, qa, np.zeros(4), np.zeros(4)).tau_a
        big = np.abs(ours).max()
        grad = np.zeros(4)
        for i in range(4):
            e = np.zeros(4)
            e[i] = h
            grad[i] = (chain.potential(qa + e) - chain.potential(qa - e)) / (2 * h)
        np.testing.assert_allclose(grad, ours, rtol=0, atol=1e-3 + 1e-7 * big)
        chain.close(qa)
        d = chain.d
        d.qvel[:], d.qacc[:] = 0, 0
        mujoco.mj_inverse(m, d)
        _, J = chain.equality()
        null = np.linalg.svd(J)[2][np.linalg.matrix_rank(J) :].T  # (nv, 4)
        act = [chain.dadr[r] for r in ACT]
        Phi = null @ np.linalg.inv(null[act])
        mj_user = Phi.T @ d.qfrc_inverse
        np.testing.assert_allclose(mj_user * scale, ours, rtol=0, atol=1e-7 * big)
        assert abs(ours[0]) < 1e-6 * big  # gravity does not turn the swing


def test_holding_forces_keep_mujoco_still(imported, mj):
    """Our static forces as MuJoCo joint forces: MuJoCo's forward dynamics nearly holds the chain still.

    A sanity check of signs and mapping only: MuJoCo's constraints are soft, and even stiffened
    (solimp 0.9999, solref 2 ms) they leave a residual acceleration of the actuated joints of about 5 % of
    the let-go (no force) one, whatever the force's last digits (1e-3 more force changes it by 1e-3 m/s2).
    The exact comparisons are the two of :func:`test_static_cylinder_forces_match_mujoco`.
    """
    report, model = imported
    mujoco, m0 = mj
    m = mujoco.MjModel.from_xml_path(str(MJCF))
    m.opt.jacobian = m0.opt.jacobian
    m.eq_solimp[:, :2] = 0.9999
    m.eq_solref[:, 0] = 0.002
    chain = MjChain(mujoco, m, report)
    act = [chain.dadr[r] for r in ACT]
    for qa in QA[1:3]:
        ours = ep.inverse_dynamics(model, qa, np.zeros(4), np.zeros(4)).tau_a
        chain.close(qa)
        d = chain.d
        d.qvel[:] = 0
        d.qfrc_applied[:] = 0
        mujoco.mj_forward(m, d)
        falling = np.abs(d.qacc[act]).max()
        for r, f in zip(ACT, ours):
            d.qfrc_applied[chain.dadr[r]] = report.joints[r].scale * f
        mujoco.mj_forward(m, d)
        assert np.abs(d.qacc[act]).max() < 0.1 * falling


def test_kinetic_energy_matches_mujoco(imported, mj, rng):
    """At our consistent velocity (v = Phi qa_dot, mapped to MuJoCo's qvel): MuJoCo's constraint rows give
    J qvel = 0 and mj_energyVel equals 0.5 v^T M v of our tree, both to 1e-9 relative (round-off)."""
    report, model = imported
    mujoco, m = mj
    chain = MjChain(mujoco, m, report)
    data = model.pin_model.createData()
    for qa in QA:
        dqa = rng.normal(size=4) * np.array([0.5, 0.2, 0.2, 0.2])
        q, v, _ = ep.complete_state(model, qa, dqa, np.zeros(4))
        M = pin.crba(model.pin_model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        ke = 0.5 * v @ M @ v
        chain.close(qa)
        d = chain.d
        for r, jm in report.joints.items():
            d.qvel[chain.dadr[r]] = jm.scale * v[model.joint_index(r)]
        _, J = chain.equality()
        assert np.abs(J @ d.qvel).max() < 1e-9 * np.abs(d.qvel).max()
        mujoco.mj_forward(m, d)
        assert d.energy[1] == pytest.approx(ke, rel=1e-9)


def test_masses_match_mujoco(imported, mj):
    report, _ = imported
    mujoco, m = mj
    truck = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "dump_truck")
    assert mujoco.mj_getTotalmass(m) - m.body_mass[truck] == pytest.approx(report.total_mass, abs=1e-9)


# --------------------------------------------------------------------------
# URDF input: the shipped URDF renamed, cut open, with the loop pairs in the role map
# --------------------------------------------------------------------------
def _cut_open_urdf(model, tmp_path, point_b=None):
    """The shipped URDF renamed u_*, cut open, and its role map (the loop pairs; ``point_b``: loop -> a point)."""
    src = (model.folder / "excavator.urdf").read_text()
    names = {n: f"u_{n}" for n in re.findall(r'<(?:link|joint) name="([^"]+)"', src)}
    (tmp_path / "mine.urdf").write_text(
        re.sub(r'(name|link)="([^"]+)"', lambda mt: f'{mt[1]}="{names.get(mt[2], mt[2])}"', src)
    )
    roles = ROLES.read_text().replace('site = "teeth"', 'frame = "u_bucket_tip"')
    for r in ep.model.TOPOLOGY:
        roles = re.sub(rf'^{r} = "[^"]+"', f'{r} = "u_{r}"', roles, flags=re.M)
    for k, lp in enumerate(model.loops):
        pb = (point_b or {}).get(k, lp.point_b)
        roles += (
            f'\n[[loop]]\nlink_a = "u_{lp.link_a}"\npoint_a = {lp.point_a.tolist()}\n'
            f'link_b = "u_{lp.link_b}"\npoint_b = {np.asarray(pb, float).tolist()}\n'
        )
    (tmp_path / "roles.toml").write_text(roles)
    return tmp_path / "mine.urdf", tmp_path / "roles.toml"


def test_urdf_round_trip(model, tmp_path):
    _cut_open_urdf(model, tmp_path)
    report = import_model(tmp_path / "mine.urdf", tmp_path / "roles.toml", tmp_path / "out")
    imp = ep.load_model(tmp_path / "out")
    assert report.kind == "urdf"
    # assembled from mid-range: the file's swing 0 and strokes are ours (root frame = the URDF's)
    np.testing.assert_allclose(report.world_from_root, np.eye(4), atol=1e-12)
    assert all(report.joints[r].scale == 1 and abs(report.joints[r].offset) < 1e-9 for r in ACT)
    for qa in QA:
        qa = np.clip(qa, imp.qa_lower, imp.qa_upper)
        tip = ep.tip_position(imp, ep.close_loops(imp, qa))
        np.testing.assert_allclose(tip, ep.tip_position(model, ep.close_loops(model, qa)), atol=1e-9)
        ta = ep.inverse_dynamics(model, qa, np.full(4, 0.1), np.zeros(4)).tau_a
        tb = ep.inverse_dynamics(imp, qa, np.full(4, 0.1), np.zeros(4)).tau_a
        np.testing.assert_allclose(tb, ta, atol=1e-9 * np.abs(ta).max())


# --------------------------------------------------------------------------
# What cannot be converted is refused, naming the file and the element
# --------------------------------------------------------------------------
def _variant(tmp_path: Path, *pairs: tuple[str, str]) -> tuple[Path, Path]:
    text = MJCF.read_text()
    for old, new in pairs:
        assert old in text
        text = text.replace(old, new, 1)
    (tmp_path / "v.xml").write_text(text)
    (tmp_path / "roles.toml").write_text(ROLES.read_text())
    return tmp_path / "v.xml", tmp_path / "roles.toml"


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('axis="0 0 1" range="-170 170"', 'axis="0 0.1 1" range="-170 170"', "swing axis must be vertical"),
        ('<site name="teeth" pos="0 0 0"', '<site name="teeth" pos="0 0.3 0"', "off the plane"),
        ('<joint name="rocker_hinge" pos', '<joint name="rocker_hinge" armature="2" pos', "armature"),
        (
            '<joint name="rocker_hinge" pos="0.35 0 0" axis="0 -1.0 0"/>',
            '<joint name="rocker_hinge" pos="0.35 0 0" axis="0.05 -1 0"/>',
            "front must be planar",
        ),
        ('<site name="teeth"', '<joint name="tooth_tilt"/><site name="teeth"', "has no role"),
        ('name="bucket_ram_pin" body1="bucket_ram_rod"', 'name="bucket_ram_pin" body1="stick"', "not one of the"),
    ],
)
def test_refusals(tmp_path, old, new, message):
    src, roles = _variant(tmp_path, (old, new))
    with pytest.raises(ImporterError, match=message) as exc:
        import_model(src, roles, tmp_path / "out")
    assert str(src) in str(exc.value)
    assert not (tmp_path / "out").exists()


def test_lock_and_free_joint(tmp_path):
    """A joint without a role can be locked; a free joint on the top body is dropped (fixed on the ground)."""
    src, roles = _variant(
        tmp_path,
        ('<site name="teeth"', '<joint name="tooth_tilt" axis="1 0 0"/><site name="teeth"'),
        ('<inertial pos="0 0 0" mass="11500.0"', '<freejoint name="float"/><inertial pos="0 0 0" mass="11500.0"'),
    )
    roles.write_text(roles.read_text().replace("ground_z = 0.0", 'ground_z = 0.0\nlock = ["tooth_tilt"]'))
    report = import_model(src, roles, tmp_path / "out")
    assert any("locked" in n for n in report.notes)
    assert any("free joint" in n for n in report.notes)
    assert ep.load_model(tmp_path / "out").total_mass == pytest.approx(29300.0)


def test_roles_errors_name_file_table_key(tmp_path):
    text = ROLES.read_text()
    cases = [
        (text.replace("[tip]", "[tip]\ncolour = 1"), r"\[tip\]: unknown keys \['colour'\]"),
        (text.replace('h_link_pivot = "dogbone_hinge"\n', ""), r"missing roles \['h_link_pivot'\]"),
        (text.replace("relief_pressure = 34300000.0", "relief_pressure = 343.0"), r"\[hydraulics\] .*bar"),
        (text.replace("[[cylinder]]\n", "[[cylinder]]\nlength_min = 2.0\n", 1), "disagree with the range"),
        (text.replace("[bucket]", "[buckets]"), "unknown tables"),
    ]
    for k, (bad, pattern) in enumerate(cases):
        path = tmp_path / f"roles{k}.toml"
        path.write_text(bad)
        with pytest.raises(ImporterError, match=pattern) as exc:
            import_model(MJCF, path, tmp_path / f"out{k}")
        assert str(path) in str(exc.value)


def test_out_folder_replaced_only_with_force_and_never_half_written(tmp_path, imported):
    out = tmp_path / "m"
    shutil.copytree(imported[0].out, out)
    with pytest.raises(ImporterError, match="force=True"):
        import_model(MJCF, ROLES, out)
    import_model(MJCF, ROLES, out, force=True)
    # a result that does not load (operating mass 10 % off) leaves the old folder and no staging folder
    roles = tmp_path / "r.toml"
    roles.write_text(ROLES.read_text().replace("ground_z = 0.0", "ground_z = 0.0\noperating_mass = 32000.0"))
    before = (out / "machine.toml").read_text()
    with pytest.raises(ImporterError, match="does not load"):
        import_model(MJCF, roles, out, force=True)
    assert (out / "machine.toml").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m", "r.toml"]
    foreign = tmp_path / "theirs"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("x")
    with pytest.raises(ep.ExcavatorPinError, match="did not write"):
        import_model(MJCF, ROLES, foreign, force=True)
    assert (foreign / "notes.txt").read_text() == "x"


def test_machine_fragment_and_ground_height(tmp_path):
    """The machine data may come from a machine.toml fragment; ground_z moves the root frame."""
    text = ROLES.read_text()
    head, machine = text.split("[hydraulics]", 1)
    (tmp_path / "machine-data.toml").write_text("[hydraulics]" + machine)
    (tmp_path / "roles.toml").write_text(
        head.replace("ground_z = 0.0", 'ground_z = -0.25\nmachine = "machine-data.toml"')
    )
    report = import_model(MJCF, tmp_path / "roles.toml", tmp_path / "out")
    assert report.world_from_root[2, 3] == pytest.approx(-0.25)
    model = ep.load_model(tmp_path / "out")
    assert model.hydraulics.relief_pressure == pytest.approx(34.3e6)
    (tmp_path / "roles.toml").write_text(
        text.replace("ground_z = 0.0", 'ground_z = 0.0\nmachine = "machine-data.toml"')
    )
    with pytest.raises(ImporterError, match="both here and in"):
        import_model(MJCF, tmp_path / "roles.toml", tmp_path / "out2")


def test_a_joint_and_its_body_may_share_a_name(tmp_path):
    src, roles = _variant(tmp_path, ('name="bucket_hinge"', 'name="bucket"'))
    roles.write_text(roles.read_text().replace('bucket_pivot = "bucket_hinge"', 'bucket_pivot = "bucket"'))
    report = import_model(src, roles, tmp_path / "out")
    assert report.joints["bucket_pivot"].user == "bucket"
    # our link "bucket" keeps its name; the joint is written under its role's name, and the report says so
    imp = ep.load_model(tmp_path / "out")
    assert imp.joint_name("bucket_pivot") == "bucket_pivot" and imp.joint_name("arm_pivot") == "stick_hinge"
    assert any("'bucket' (bucket_pivot) is written as 'bucket_pivot'" in n for n in report.notes)


def test_ground_height_is_range_checked_and_plausible(tmp_path):
    """[import] ground_z: a mm slip is refused with the unit; a ground at the carrier's height (the
    undercarriage's centre of mass on it) or far below is refused naming the role map, unless forced."""
    text = ROLES.read_text()
    for k, (g, pattern) in enumerate(
        [
            ("565", r"\[import\] field 'ground_z': 565 m .* looks like mm \(565 mm = 0.565 m\)"),
            ("0.565", r"\[import\] ground_z = 0.565 m puts the ground too high: .* 0.000 m above it"),
            ("-1.5", r"\[import\] ground_z = -1.5 m puts the ground too low: .* 2.065 m above it"),
        ]
    ):
        path = tmp_path / f"r{k}.toml"
        path.write_text(text.replace("ground_z = 0.0", f"ground_z = {g}"))
        with pytest.raises(ImporterError, match=pattern) as exc:
            import_model(MJCF, path, tmp_path / f"out{k}")
        assert str(path) in str(exc.value) and "\n" not in str(exc.value)
        assert not (tmp_path / f"out{k}").exists()
    # forced: written, with the warning in the report and the README
    report = import_model(MJCF, tmp_path / "r2.toml", tmp_path / "forced", force=True)
    assert any("puts the ground too low" in w for w in report.warnings)
    assert "puts the ground too low" in (tmp_path / "forced" / "README.md").read_text()
    # the shipped 30 t's undercarriage centre of mass is 0.565 m above the ground, under the boom pivot at 2.05 m
    model = ep.load_model(tmp_path / "forced")
    assert model.pin_model.inertias[0].lever[2] == pytest.approx(0.565 + 1.5)


def test_circuit_table_is_imported_and_checked(tmp_path, imported, model):
    """[circuit] in the role map (or its fragment) becomes machine.toml's; without it, model = "circuit" warns
    that the circuit is the uncalibrated design-rule default; a bad value names the role map's table and key."""
    from excavator_pin.circuitspec import circuit_spec

    report, imp = imported
    assert not any("[circuit]" in w for w in report.warnings)
    a, b = circuit_spec(imp), circuit_spec(model)
    assert a.engine_speed == b.engine_speed and a.spool_flow == b.spool_flow and a.regeneration == b.regeneration
    assert a.pump_displacement == b.pump_displacement
    text = ROLES.read_text()
    bare = text[: text.index("\n[circuit]\n")] + "\n"
    (tmp_path / "bare.toml").write_text(bare)
    r = import_model(MJCF, tmp_path / "bare.toml", tmp_path / "bare")
    (w,) = [w for w in r.warnings if "[circuit]" in w]
    assert str(tmp_path / "bare.toml") in w and "design-rule defaults" in w and "not calibrated" in w
    assert circuit_spec(ep.load_model(tmp_path / "bare")).sources["engine_speed"].startswith("[rule]")
    bad = text.replace("power = 219.91", "power = 2100")
    (tmp_path / "bad.toml").write_text(bad)
    with pytest.raises(ImporterError) as exc:
        import_model(MJCF, tmp_path / "bad.toml", tmp_path / "bad")
    msg = str(exc.value)
    assert msg.startswith(f"{tmp_path / 'bad.toml'}: [circuit] field 'engine_speed'.power") and ".import-" not in msg
    (tmp_path / "typo.toml").write_text(text.replace("[circuit]\n", "[circuit]\nengine_sped = 1\n"))
    with pytest.raises(ImporterError, match=r"\[circuit\]: unknown keys \['engine_sped'\]"):
        import_model(MJCF, tmp_path / "typo.toml", tmp_path / "typo")


def test_urdf_loop_point_slips_are_named(model, tmp_path):
    """A loop point in mm names [[loop]] k point_b and the unit; a misplaced one that stops the linkage says
    which stroke end it cannot reach, from where (not "(of 0.0000 m)")."""
    pb = model.loops[0].point_b
    src, roles = _cut_open_urdf(model, tmp_path, {0: pb * 1e3})
    with pytest.raises(ImporterError, match=r"\[\[loop\]\] 1 point_b: .* farther than 30 m .* looks like mm") as exc:
        import_model(src, roles, tmp_path / "out")
    assert str(roles) in str(exc.value)
    pb = pb.copy()
    pb[0] += 0.3
    src, roles = _cut_open_urdf(model, tmp_path, {0: pb})
    with pytest.raises(ImporterError) as exc:
        import_model(src, roles, tmp_path / "out")
    msg = str(exc.value)
    assert "the boom cylinder cannot reach its retracted stroke end: from the file's stroke 0.7265 m toward" in msg
    assert "(of " not in msg and "misplaced loop point" in msg
