"""The dynamics engine of one model: Pinocchio's models and data, index sets and the kernels' arrays.

One :class:`_Engine` per :class:`~excavator_pin.model.ExcavatorModel` (kept in the
model, built on first use): a private copy of the Pinocchio model whose bucket
inertia carries the payload, a unit-payload model, the planar mechanism, the
packed constants and scratch arrays of :mod:`excavator_pin.kernels`, and the
buffer layouts per number of samples. :func:`_tree` runs the tree's inverse
dynamics: values by the compiled RNEA of :mod:`excavator_pin.kernels.rnea` (all
samples in one call), derivatives by Pinocchio sample by sample. Not thread-safe:
one model per thread.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..model import ExcavatorModel

#: Loop gap (m) above which the closed-form configuration is polished by Newton's method.
_GAP = 1e-12


class _Engine:
    """Preallocated Pinocchio models/data, index sets and the kernels' arrays for one ExcavatorModel."""

    def __init__(self, model: ExcavatorModel):
        self.model = model
        pm = model.pin_model
        # private copy whose bucket inertia carries the payload
        self.dyn_model = pin.Model(pm)
        self.dyn_data = self.dyn_model.createData()
        self.bucket_joint = pm.frames[model.bucket_frame].parentJoint
        self.bucket_inertia = pin.Inertia(pm.inertias[self.bucket_joint])
        b = model.bucket
        self.soil_centroid = np.asarray(b.soil_centroid, float)
        self.soil_gyration = np.diag(np.asarray(b.soil_gyration, float))
        self.unit_model = pin.Model(pm)
        for j in range(self.unit_model.njoints):
            self.unit_model.inertias[j] = pin.Inertia.Zero()
        self.unit_model.inertias[self.bucket_joint] = pin.Inertia(1.0, self.soil_centroid, self.soil_gyration)
        self.unit_data = self.unit_model.createData()
        self.bucket_parameters = self.bucket_inertia.toDynamicParameters()
        self.unit_parameters = self.unit_model.inertias[self.bucket_joint].toDynamicParameters()
        self.current_payload = 0.0
        self.A = model.idx_a
        self.P = model.idx_p
        self.nl = len(model.loops)
        # the planar mechanism (frames: loop points a, loop points b, tip), built and checked by load_model
        self.mech = model._extra["planar"]
        self.nv, self.na, self.nc = model.nv, model.na, model.nc
        # bucket angle phi = theta + alpha + beta = angle_row @ q
        self.angle_row = np.zeros(self.nv)
        for name in ("boom_pivot", "arm_pivot", "bucket_pivot"):
            self.angle_row[model.joint_index(name)] = 1.0
        # the compiled kernels' arrays (excavator_pin.kernels): closed-form seed, mechanism, hydraulics
        g = model.geometry
        self.geo = np.array([g.A, g.D, g.E, g.B, g.P, g.Q, g.U, g.F, g.J_side, g.G_h, g.C, g.G_b], float)
        self.seed_q = np.array([model.joint_index(n) for n in _SEED_JOINTS], np.int64)
        self.hyd = np.array([c.head_area for c in model.cylinders] + [c.rod_area for c in model.cylinders], float)
        self.hyd = np.append(self.hyd, float(model.swing.volume_per_radian))
        # the unit payload's forces come from the planar kinematics when the upper structure turns
        # about its own z axis (a revolute-z swing on the fixed root) and the payload sits on the tip's link
        mech, root = self.mech, pm.frames[model.plane_frame].parentJoint
        planar_index = {int(v): i for i, v in enumerate(mech.iv)}
        self.payload_joint = planar_index.get(pm.joints[self.bucket_joint].idx_v, -1)
        self.compiled_unit = (
            pm.joints[root].shortname() == "JointModelRZ"
            and pm.parents[root] == 0
            and np.allclose(pm.jointPlacements[root].rotation, np.eye(3), rtol=0, atol=1e-15)
            and pm.frames[model.plane_frame].placement.isIdentity(1e-15)
            and self.payload_joint >= 0
            and int(mech.frame_joint[2 * mech.loops]) == self.payload_joint
        )
        self.swing_v = pm.joints[root].idx_v
        self.pay = np.concatenate([self.soil_centroid, np.diag(self.soil_gyration), pm.gravity.linear]).astype(float)
        self.dims = {"na": self.na, "nv": self.nv, "nc": self.nc, "ncyl": len(model.cylinders), "m": len(mech.chain)}
        self._kernels = None
        self._layouts = {}
        self._rnea = None  # (kernel, packed tree) of the value-only RNEA, False if the tree has other joints

    def kernels(self):
        """The compiled kernels (compiled or loaded from the cache on first use, announced in the log)."""
        if self._kernels is None:
            from .. import kernels

            pj = self.payload_joint if self.compiled_unit else -1
            self.mi, self.mj, self.frame_t, self.support, self.owner = kernels.pack_mechanism(
                self.mech, self.seed_q, pj, self.swing_v
            )
            m = self.model
            self.cf = kernels.pack_closed_form(
                self.geo, m.geometry.length_offset, m.q_lower, m.q_upper, m.qa_lower, m.qa_upper
            )
            self.fc, self.mi = kernels.pack_constants(
                self.mi, self.cf, self.mj, self.frame_t, self.support, self.owner, self.angle_row, self.pay, self.hyd
            )
            # Pinocchio writes tau, dtau/dq, dtau/dv and M into the same Data arrays every call and
            # returns views of them: one sample's (1, ...) views are made once (checked), not per call
            z, dm, dd = np.zeros(self.nv), self.dyn_model, self.dyn_data
            r1, r2 = pin.computeRNEADerivatives(dm, dd, z, z, z), pin.computeRNEADerivatives(dm, dd, z, z, z)
            shared = all(np.shares_memory(x, y) for x, y in zip(r1, r2)) and np.shares_memory(dd.tau, dd.tau)
            self.pin_views = (dd.tau[None], *(x[None] for x in r1)) if shared else None
            nf, ni = kernels.scratch_sizes(self.mi)
            # the kernels' work arrays (not thread-safe, as the Pinocchio data above: one model per thread)
            self.sf, self.si = np.empty(nf), np.empty(ni, np.int64)
            self._layout_fn = kernels.layout
            self._kernels = kernels.get()
        return self._kernels

    def layout(self, N: int, deriv: bool) -> tuple:
        """The kernels' buffer layout for N samples (cached): ``(lay, osize, ospec, wsize, wfields, single)``.

        ``lay``: the out then the work offsets (int64); ``ospec``: the out fields as (name, start,
        stop, shape); ``wfields``: name -> (start, stop, shape) of the work fields; ``single``: the
        out fields of one sample: vectors (name, start, stop), runs of matrices of one row width
        ([(name, row slice)], start, stop, width) and scalars (name, start).
        """
        key = (N, deriv)
        lay = self._layouts.get(key)
        if lay is None:
            if len(self._layouts) > 64:
                self._layouts.clear()
            oo, osize, ospec, wo, wsize, wspec = self._layout_fn(N, self.dims, deriv)
            wf = {n: (a, b, sh) for n, a, b, sh in wspec}
            # one sample's matrices: consecutive ones of one row width w are row slices of one (-1, w) block
            runs = []
            for n, a, b, sh in ospec:
                if len(sh) > 2:
                    w = sh[-1]
                    if runs and runs[-1][3] == w and runs[-1][2] == a:
                        runs[-1][0].append((n, slice(runs[-1][4], runs[-1][4] + sh[1])))
                        runs[-1][2], runs[-1][4] = b, runs[-1][4] + sh[1]
                    else:
                        runs.append([[(n, slice(0, sh[1]))], a, b, w, sh[1]])
            single = (
                [(n, a, b) for n, a, b, sh in ospec if len(sh) == 2],
                [(rows, a, b, w) for rows, a, b, w, _ in runs],
                [(n, a) for n, a, b, sh in ospec if len(sh) == 1],
            )
            offsets = np.concatenate([oo, wo])
            lay = self._layouts[key] = (offsets, osize, ospec, wsize, wf, single)
        return lay

    def rnea(self):
        """``(kernel, packed)`` of the compiled value-only RNEA (:mod:`excavator_pin.kernels.rnea`) of the
        tree, packed once (the bucket's parameters per sample: its own plus the payload's), or None when
        the tree has a joint type the kernel does not run (then Pinocchio runs it)."""
        if self._rnea is None:
            from ..kernels import rnea as kr

            packed = kr.pack_tree(self.dyn_model, self.bucket_joint, self.bucket_parameters, self.unit_parameters)
            self._rnea = False if packed is None else (kr.get(), packed)
        return self._rnea or None

    def set_payload(self, m: float) -> None:
        """The bucket's inertia with m kg of soil (its dynamic parameters are linear in m)."""
        if m != self.current_payload:
            params = self.bucket_parameters + m * self.unit_parameters
            self.dyn_model.inertias[self.bucket_joint] = pin.Inertia.FromDynamicParameters(params)
            self.current_payload = m


#: The passive joints the closed-form seed sets, in the order of :func:`excavator_pin.kernels.closed_form._closed_form`.
_SEED_JOINTS = (
    "boom_pivot",
    "boom_cylinder_pivot",
    "arm_pivot",
    "arm_cylinder_pivot",
    "bucket_cylinder_pivot",
    "side_link_pivot",
    "h_link_pivot",
    "bucket_pivot",
)


def _engine(model: ExcavatorModel) -> _Engine:
    eng = model._extra.get("dynamics_engine")
    if eng is None:
        eng = model._extra["dynamics_engine"] = _Engine(model)
    return eng


def _c(x: np.ndarray) -> np.ndarray:
    """x as a C-contiguous, writeable float64 array (the kernels' layout), copied only if it is not."""
    if type(x) is np.ndarray and x.dtype == np.float64:
        fl = x.flags
        if fl.c_contiguous and fl.writeable:
            return x
    return np.array(x, dtype=np.float64, order="C")


def _tree(
    eng: _Engine, Q, V, Acc, mass, deriv: bool, TR, DTQ=None, DTV=None, MM=None, UNIT=None, *, compiled: bool = True
) -> None:
    """The tree's inverse dynamics, per sample, into ``TR`` and, with derivatives, ``DTQ, DTV, MM`` (and
    ``UNIT``, the unit payload's inverse dynamics, unless it is None: the kernels compute it).

    Values only (``deriv`` False) and ``compiled``: the compiled RNEA of :mod:`excavator_pin.kernels.rnea`
    runs all samples in one call (the same numbers to round-off), unless the tree has a joint type it
    does not run; otherwise, and with derivatives, Pinocchio's ``rnea`` / ``computeRNEADerivatives`` per
    sample. Either way the model carries the last sample's payload afterwards; Pinocchio's ``dyn_data``
    is left as it was by the compiled route (nothing reads it after a value-only call).
    ``MM`` receives what ``computeRNEADerivatives`` fills: the upper triangle of the mass matrix.
    """
    N = Q.shape[0]
    if not deriv and compiled and N > 0 and _tree_compiled(eng, Q, V, Acc, mass, TR):
        return
    dm, dd = eng.dyn_model, eng.dyn_data
    ml = mass.tolist()
    varying = N > 1 and min(ml) != max(ml)
    eng.set_payload(ml[0])
    if varying:  # the bucket's dynamic parameters of every sample at once (set_payload's sum, element by element)
        params = eng.bucket_parameters + np.multiply.outer(np.array(ml), eng.unit_parameters)
        bj, inertia = eng.bucket_joint, pin.Inertia.FromDynamicParameters
    # rows as views by iteration (Q[k] each time costs as much); Pinocchio's tau is the same array every call
    pv = getattr(eng, "pin_views", None)
    tau = pv[0][0] if pv is not None else None
    if not deriv:
        rnea = pin.rnea
        for k, (q, v, a) in enumerate(zip(Q, V, Acc)):
            if varying and ml[k] != eng.current_payload:
                dm.inertias[bj] = inertia(params[k])
                eng.current_payload = ml[k]
            TR[k] = rnea(dm, dd, q, v, a)
        return
    crd, rnea, um, ud = pin.computeRNEADerivatives, pin.rnea, eng.unit_model, eng.unit_data
    for k, (q, v, a) in enumerate(zip(Q, V, Acc)):
        if varying and ml[k] != eng.current_payload:
            dm.inertias[bj] = inertia(params[k])
            eng.current_payload = ml[k]
        DTQ[k], DTV[k], MM[k] = crd(dm, dd, q, v, a)
        TR[k] = dd.tau if tau is None else tau  # computeRNEADerivatives also runs the RNEA
        if UNIT is not None:
            UNIT[k] = rnea(um, ud, q, v, a)


def _tree_compiled(eng: _Engine, Q, V, Acc, mass, TR) -> bool:
    """The value-only tree RNEA by the compiled kernel into ``TR``; False (nothing done) if it cannot run it."""
    rn = eng.rnea()
    if rn is None:
        return False
    kernel, packed = rn
    N, nv = Q.shape[0], eng.nv
    mass = np.asarray(mass)
    if not (Q.shape == V.shape == Acc.shape == TR.shape == (N, nv) and mass.shape == (N,)):
        return False
    out = TR if _writeable_c(TR) else np.empty((N, nv))
    kernel(_c(Q), _c(V), _c(Acc), _c(mass), *packed, out)
    if out is not TR:
        TR[...] = out
    eng.set_payload(float(mass[-1]))  # as the Pinocchio loop leaves the model
    return True


def _writeable_c(x) -> bool:
    return type(x) is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous and x.flags.writeable
