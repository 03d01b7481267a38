"""The tree's inverse dynamics (recursive Newton-Euler, values only), compiled: N samples in one call.

The value-only twin of ``pinocchio.rnea`` for the cut-open tree of the closed-chain layer
(:func:`excavator_pin.dynamics.engine._tree`): a Python loop of ``pin.rnea`` costs some 3 us a sample,
almost all of it the call itself; this kernel runs the samples in one compiled loop. The algorithm is
Featherstone's, as Pinocchio writes it, in each joint's frame with spatial vectors ordered (linear,
angular):

* forward pass, joint i with parent p, placement ``liMi = (R, p)`` (the joint's frame in its
  parent's) and motion subspace ``S``: ``v_i = liMi^-1 v_p + S qd_i``,
  ``a_i = liMi^-1 a_p + S qdd_i + v_i x (S qd_i)``, the base's acceleration ``-g`` (gravity as a base
  acceleration), ``f_i = I_i a_i + v_i x* (I_i v_i)``;
* backward pass: ``tau_i = S^T f_i + armature_i qdd_i``, ``f_p += liMi f_i``.

Supported joints (one coordinate each, ``nq = nv``): revolute about x, y, z or any unit axis
(Pinocchio's RX, RY, RZ, RevoluteUnaligned) and prismatic along x, y, z or any axis (PX, PY, PZ,
PrismaticUnaligned); :func:`pack_tree` returns None for any other model, and the caller keeps
Pinocchio. The bodies' inertias enter through their dynamic parameters
``(m, m c, I_o)`` (Pinocchio's ``toDynamicParameters``: the rotational inertia about the joint's
origin, its lower triangle xx, xy, yy, xz, yz, zz), in which the spatial inertia is linear: the
payload body's parameters of sample k are ``base + mass[k] unit``, as
:meth:`excavator_pin.dynamics.engine._Engine.set_payload` sums them.

Compiled (or loaded from numba's on-disk cache, keyed to all kernel sources, :mod:`.jit`) on first use
by :func:`get`, one signature. ``tests/test_kernels_rnea.py`` checks it against ``pinocchio.rnea``.
Units: SI (m, rad, kg, N, N m, s).
"""

from __future__ import annotations

import logging
import threading

import numba
import numpy as np

from .jit import compiled, prepare

log = logging.getLogger(__name__)

__all__ = ["PRISMATIC", "REVOLUTE", "get", "pack_tree"]

#: seconds a cold compile of this kernel takes (2-core machine, loaded), for the log message
COLD_COMPILE_SECONDS = 5

#: joint kinds of the packed arrays
REVOLUTE, PRISMATIC = 0, 1

#: Pinocchio's joint types the kernel runs: kind and fixed axis (None: the joint's own ``axis``)
_JOINTS = {
    "JointModelRX": (REVOLUTE, (1.0, 0.0, 0.0)),
    "JointModelRY": (REVOLUTE, (0.0, 1.0, 0.0)),
    "JointModelRZ": (REVOLUTE, (0.0, 0.0, 1.0)),
    "JointModelRevoluteUnaligned": (REVOLUTE, None),
    "JointModelPX": (PRISMATIC, (1.0, 0.0, 0.0)),
    "JointModelPY": (PRISMATIC, (0.0, 1.0, 0.0)),
    "JointModelPZ": (PRISMATIC, (0.0, 0.0, 1.0)),
    "JointModelPrismaticUnaligned": (PRISMATIC, None),
}


def pack_tree(pm, payload_body: int = -1, base=None, unit=None) -> tuple | None:
    """The arrays of :func:`_rnea` for a Pinocchio model, or None if it has a joint the kernel does not run.

    Args:
        pm: a ``pinocchio.Model`` (read only).
        payload_body: the joint whose body carries the payload (its parameters vary per sample), or -1.
        base, unit: (10,) that body's dynamic parameters without payload and per kg of payload (used
            instead of its inertia in ``pm``); ignored without a payload body.

    Returns:
        ``(ji, jf, bp, payload_body, unit, gravity, armature)``: ``ji`` (nj, 4) int64 parent, kind
        (:data:`REVOLUTE`, :data:`PRISMATIC`), idx_q, idx_v of each joint (row 0: the universe);
        ``jf`` (nj, 15) axis (3), placement rotation in the parent's frame (9, row-major) and
        translation (3, m); ``bp`` (nj, 10) dynamic parameters (kg, kg m, kg m^2); ``unit`` (10,);
        ``gravity`` (6,) Pinocchio's gravity (linear m/s^2, angular rad/s^2); ``armature`` (nv,)
        (kg m^2 or kg). None when a joint is not one of the supported types, has other than one
        coordinate, or the model's sizes disagree.
    """
    nj, nv = int(pm.njoints), int(pm.nv)
    if nj < 1 or int(pm.nq) != nv or nv != nj - 1 or len(pm.parents) != nj:
        return None
    ji = np.zeros((nj, 4), np.int64)
    jf = np.zeros((nj, 15))
    bp = np.zeros((nj, 10))
    for j in range(1, nj):
        jm = pm.joints[j]
        spec = _JOINTS.get(jm.shortname())
        if spec is None or jm.nq != 1 or jm.nv != 1:
            return None
        kind, axis = spec
        if axis is None:
            axis = np.asarray(jm.extract().axis, float).reshape(3)
        parent = int(pm.parents[j])
        if not 0 <= parent < j:
            return None
        placement = pm.jointPlacements[j]
        ji[j] = parent, kind, jm.idx_q, jm.idx_v
        jf[j, :3] = axis
        jf[j, 3:12] = np.asarray(placement.rotation, float).reshape(9)
        jf[j, 12:] = np.asarray(placement.translation, float).reshape(3)
        bp[j] = np.asarray(pm.inertias[j].toDynamicParameters(), float).reshape(10)
    if not np.all(np.isfinite(jf)) or not np.all(np.isfinite(bp)):
        return None
    unit_p = np.zeros(10)
    if payload_body >= 1:
        bp[payload_body] = np.asarray(base, float).reshape(10)
        unit_p[:] = np.asarray(unit, float).reshape(10)
    else:
        payload_body = -1
    gravity = np.concatenate([np.asarray(pm.gravity.linear, float), np.asarray(pm.gravity.angular, float)])
    armature = np.asarray(pm.armature, float).reshape(nv).copy()
    return ji, jf, bp, int(payload_body), unit_p, gravity, armature


@compiled
def _rnea(Q, V, A, mass, ji, jf, bp, payload_body, unit, gravity, armature, TR):
    """The tree's joint efforts ``TR`` (N, nv) (N m, N) of N samples ``Q, V, A`` (N, nq), (N, nv), (N, nv).

    mass: (N,) the payload (kg) of each sample (unused without a payload body); the model's arrays as
    :func:`pack_tree` returns them.
    """
    N = Q.shape[0]
    nj = ji.shape[0]
    R = np.empty((nj, 9))  # liMi: rotation (row-major) and translation of each joint's frame in its parent's
    t = np.empty((nj, 3))
    v = np.zeros((nj, 6))  # spatial velocity, acceleration, force of each body in its joint's frame
    a = np.zeros((nj, 6))
    f = np.zeros((nj, 6))
    P = np.empty(10)
    for k in range(N):
        a[0, 0], a[0, 1], a[0, 2] = -gravity[0], -gravity[1], -gravity[2]
        a[0, 3], a[0, 4], a[0, 5] = -gravity[3], -gravity[4], -gravity[5]
        for i in range(1, nj):
            par, kind, iq, iv = ji[i, 0], ji[i, 1], ji[i, 2], ji[i, 3]
            ux, uy, uz = jf[i, 0], jf[i, 1], jf[i, 2]
            q, qd, qdd = Q[k, iq], V[k, iv], A[k, iv]
            # ---- the joint's placement in its parent's frame: liMi = placement * joint(q)
            r0, r1, r2, r3, r4, r5, r6, r7, r8 = (
                jf[i, 3],
                jf[i, 4],
                jf[i, 5],
                jf[i, 6],
                jf[i, 7],
                jf[i, 8],
                jf[i, 9],
                jf[i, 10],
                jf[i, 11],
            )
            px, py, pz = jf[i, 12], jf[i, 13], jf[i, 14]
            if kind == 0:  # rotation about u by q (Rodrigues), composed after the placement's
                c, s = np.cos(q), np.sin(q)
                w1 = 1.0 - c
                j0 = c + w1 * ux * ux
                j1 = w1 * ux * uy - s * uz
                j2 = w1 * ux * uz + s * uy
                j3 = w1 * ux * uy + s * uz
                j4 = c + w1 * uy * uy
                j5 = w1 * uy * uz - s * ux
                j6 = w1 * ux * uz - s * uy
                j7 = w1 * uy * uz + s * ux
                j8 = c + w1 * uz * uz
                R[i, 0] = r0 * j0 + r1 * j3 + r2 * j6
                R[i, 1] = r0 * j1 + r1 * j4 + r2 * j7
                R[i, 2] = r0 * j2 + r1 * j5 + r2 * j8
                R[i, 3] = r3 * j0 + r4 * j3 + r5 * j6
                R[i, 4] = r3 * j1 + r4 * j4 + r5 * j7
                R[i, 5] = r3 * j2 + r4 * j5 + r5 * j8
                R[i, 6] = r6 * j0 + r7 * j3 + r8 * j6
                R[i, 7] = r6 * j1 + r7 * j4 + r8 * j7
                R[i, 8] = r6 * j2 + r7 * j5 + r8 * j8
                t[i, 0], t[i, 1], t[i, 2] = px, py, pz
            else:  # translation along u by q
                R[i, 0], R[i, 1], R[i, 2], R[i, 3], R[i, 4] = r0, r1, r2, r3, r4
                R[i, 5], R[i, 6], R[i, 7], R[i, 8] = r5, r6, r7, r8
                dx, dy, dz = ux * q, uy * q, uz * q
                t[i, 0] = px + (r0 * dx + r1 * dy + r2 * dz)
                t[i, 1] = py + (r3 * dx + r4 * dy + r5 * dz)
                t[i, 2] = pz + (r6 * dx + r7 * dy + r8 * dz)
            m0, m1, m2, m3, m4, m5, m6, m7, m8 = (
                R[i, 0],
                R[i, 1],
                R[i, 2],
                R[i, 3],
                R[i, 4],
                R[i, 5],
                R[i, 6],
                R[i, 7],
                R[i, 8],
            )
            tx, ty, tz = t[i, 0], t[i, 1], t[i, 2]
            # ---- velocity: v_i = liMi^-1 v_p + S qd (lin' = R^T (lin - t x ang), ang' = R^T ang)
            vl0, vl1, vl2, va0, va1, va2 = v[par, 0], v[par, 1], v[par, 2], v[par, 3], v[par, 4], v[par, 5]
            e0 = vl0 - (ty * va2 - tz * va1)
            e1 = vl1 - (tz * va0 - tx * va2)
            e2 = vl2 - (tx * va1 - ty * va0)
            bl0 = m0 * e0 + m3 * e1 + m6 * e2
            bl1 = m1 * e0 + m4 * e1 + m7 * e2
            bl2 = m2 * e0 + m5 * e1 + m8 * e2
            ba0 = m0 * va0 + m3 * va1 + m6 * va2
            ba1 = m1 * va0 + m4 * va1 + m7 * va2
            ba2 = m2 * va0 + m5 * va1 + m8 * va2
            sx, sy, sz = ux * qd, uy * qd, uz * qd  # S qd's nonzero half
            if kind == 0:
                ba0 += sx
                ba1 += sy
                ba2 += sz
            else:
                bl0 += sx
                bl1 += sy
                bl2 += sz
            v[i, 0], v[i, 1], v[i, 2], v[i, 3], v[i, 4], v[i, 5] = bl0, bl1, bl2, ba0, ba1, ba2
            # ---- acceleration: a_i = liMi^-1 a_p + S qdd + v_i x (S qd)
            al0, al1, al2, aa0, aa1, aa2 = a[par, 0], a[par, 1], a[par, 2], a[par, 3], a[par, 4], a[par, 5]
            e0 = al0 - (ty * aa2 - tz * aa1)
            e1 = al1 - (tz * aa0 - tx * aa2)
            e2 = al2 - (tx * aa1 - ty * aa0)
            cl0 = m0 * e0 + m3 * e1 + m6 * e2
            cl1 = m1 * e0 + m4 * e1 + m7 * e2
            cl2 = m2 * e0 + m5 * e1 + m8 * e2
            ca0 = m0 * aa0 + m3 * aa1 + m6 * aa2
            ca1 = m1 * aa0 + m4 * aa1 + m7 * aa2
            ca2 = m2 * aa0 + m5 * aa1 + m8 * aa2
            if kind == 0:  # v_i x (0, s) = (lin x s, ang x s)
                cl0 += bl1 * sz - bl2 * sy
                cl1 += bl2 * sx - bl0 * sz
                cl2 += bl0 * sy - bl1 * sx
                ca0 += ba1 * sz - ba2 * sy + ux * qdd
                ca1 += ba2 * sx - ba0 * sz + uy * qdd
                ca2 += ba0 * sy - ba1 * sx + uz * qdd
            else:  # v_i x (s, 0) = (ang x s, 0)
                cl0 += ba1 * sz - ba2 * sy + ux * qdd
                cl1 += ba2 * sx - ba0 * sz + uy * qdd
                cl2 += ba0 * sy - ba1 * sx + uz * qdd
            a[i, 0], a[i, 1], a[i, 2], a[i, 3], a[i, 4], a[i, 5] = cl0, cl1, cl2, ca0, ca1, ca2
            # ---- force: f_i = I a_i + v_i x* (I v_i), I (lin, ang) = (m lin - h x ang, h x lin + I_o ang)
            if i == payload_body:
                ms = mass[k]
                for n in range(10):
                    P[n] = bp[i, n] + ms * unit[n]
            else:
                for n in range(10):
                    P[n] = bp[i, n]
            m, hx, hy, hz = P[0], P[1], P[2], P[3]
            ixx, ixy, iyy, ixz, iyz, izz = P[4], P[5], P[6], P[7], P[8], P[9]
            # momentum I v_i
            gl0 = m * bl0 - (hy * ba2 - hz * ba1)
            gl1 = m * bl1 - (hz * ba0 - hx * ba2)
            gl2 = m * bl2 - (hx * ba1 - hy * ba0)
            ga0 = (hy * bl2 - hz * bl1) + (ixx * ba0 + ixy * ba1 + ixz * ba2)
            ga1 = (hz * bl0 - hx * bl2) + (ixy * ba0 + iyy * ba1 + iyz * ba2)
            ga2 = (hx * bl1 - hy * bl0) + (ixz * ba0 + iyz * ba1 + izz * ba2)
            # I a_i
            fl0 = m * cl0 - (hy * ca2 - hz * ca1)
            fl1 = m * cl1 - (hz * ca0 - hx * ca2)
            fl2 = m * cl2 - (hx * ca1 - hy * ca0)
            fa0 = (hy * cl2 - hz * cl1) + (ixx * ca0 + ixy * ca1 + ixz * ca2)
            fa1 = (hz * cl0 - hx * cl2) + (ixy * ca0 + iyy * ca1 + iyz * ca2)
            fa2 = (hx * cl1 - hy * cl0) + (ixz * ca0 + iyz * ca1 + izz * ca2)
            # + v_i x* g = (ang x gl, ang x ga + lin x gl)
            f[i, 0] = fl0 + (ba1 * gl2 - ba2 * gl1)
            f[i, 1] = fl1 + (ba2 * gl0 - ba0 * gl2)
            f[i, 2] = fl2 + (ba0 * gl1 - ba1 * gl0)
            f[i, 3] = fa0 + (ba1 * ga2 - ba2 * ga1) + (bl1 * gl2 - bl2 * gl1)
            f[i, 4] = fa1 + (ba2 * ga0 - ba0 * ga2) + (bl2 * gl0 - bl0 * gl2)
            f[i, 5] = fa2 + (ba0 * ga1 - ba1 * ga0) + (bl0 * gl1 - bl1 * gl0)
        # ---- backward pass: tau_i = S^T f_i (+ armature qdd), f_p += liMi f_i
        for i in range(nj - 1, 0, -1):
            par, kind, iv = ji[i, 0], ji[i, 1], ji[i, 3]
            fl0, fl1, fl2, fa0, fa1, fa2 = f[i, 0], f[i, 1], f[i, 2], f[i, 3], f[i, 4], f[i, 5]
            if kind == 0:
                tau = jf[i, 0] * fa0 + jf[i, 1] * fa1 + jf[i, 2] * fa2
            else:
                tau = jf[i, 0] * fl0 + jf[i, 1] * fl1 + jf[i, 2] * fl2
            TR[k, iv] = tau + armature[iv] * A[k, iv]
            if par > 0:
                m0, m1, m2, m3, m4, m5, m6, m7, m8 = (
                    R[i, 0],
                    R[i, 1],
                    R[i, 2],
                    R[i, 3],
                    R[i, 4],
                    R[i, 5],
                    R[i, 6],
                    R[i, 7],
                    R[i, 8],
                )
                tx, ty, tz = t[i, 0], t[i, 1], t[i, 2]
                gl0 = m0 * fl0 + m1 * fl1 + m2 * fl2  # lin' = R lin, ang' = R ang + t x lin'
                gl1 = m3 * fl0 + m4 * fl1 + m5 * fl2
                gl2 = m6 * fl0 + m7 * fl1 + m8 * fl2
                f[par, 0] += gl0
                f[par, 1] += gl1
                f[par, 2] += gl2
                f[par, 3] += m0 * fa0 + m1 * fa1 + m2 * fa2 + (ty * gl2 - tz * gl1)
                f[par, 4] += m3 * fa0 + m4 * fa1 + m5 * fa2 + (tz * gl0 - tx * gl2)
                f[par, 5] += m6 * fa0 + m7 * fa1 + m8 * fa2 + (tx * gl1 - ty * gl0)


_lock = threading.Lock()
_ready = None


def get():
    """The compiled tree RNEA (compiled or loaded from the cache on first use; thread-safe, one signature:
    another argument type raises instead of compiling). Call it as
    ``kernel(Q, V, A, mass, *pack_tree(...), TR)``, every array float64 (int64 ``ji``) and C-contiguous."""
    global _ready
    if _ready is None:
        with _lock:
            if _ready is None:
                nt = numba.types
                f1, f2, i2 = nt.float64[::1], nt.float64[:, ::1], nt.int64[:, ::1]
                signature = nt.void(f2, f2, f2, f1, i2, f2, f2, nt.int64, f1, f1, f1, f2)
                prepare("tree RNEA kernel", {_rnea: signature}, COLD_COMPILE_SECONDS, log)
                _ready = _rnea
    return _ready
