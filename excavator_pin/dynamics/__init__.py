"""Projected (closed-chain) inverse dynamics with exact analytic derivatives.

For actuated motion (qa, qa_dot, qa_ddot) the tree state is completed by the
loop closure (``q = close_loops(qa)``, ``v = Phi qa_dot``, ``a = Phi qa_ddot + b``)
and the tree's inverse dynamics (Pinocchio ``rnea``, gravity included) is
projected onto the actuated coordinates (paper eq. 4-10)::

    tau_tree = rnea(q, v, a) - J_s^T f_s          (soil force f_s on the bucket tip)
    tau_a    = Phi^T tau_tree                      (swing N m, cylinder forces N)
    Jp^T lambda = tau_tree[P]                      (pin loads lambda, N)

so that ``M a + h = S_A^T tau_a + Jc^T lambda + J_s^T f_s``. ``lambda`` holds, per
loop, the in-plane force (upper-structure x and z axes, N) that the pin applies
to ``link_a`` at its pin point (``-lambda`` acts on ``link_b``).

Payload (paper eq. 13-15): soil of mass m (kg) at the bucket's soil centroid,
with inertia ``m * diag(soil_gyration)`` about it, is added to the bucket's
inertia. ``tau_tree`` is linear in m, so ``d tau_a / d m = Phi^T rnea_unit`` with
``rnea_unit`` the inverse dynamics of a unit payload alone.

Tip force (paper eq. 11): ``f_s = (f_x, f_z)`` (N) in the arm plane
(upper-structure axes), the force the soil exerts on the bucket at the tip;
``J_s`` is the tip's linear Jacobian in those axes.

Derivatives follow ``shared/notes/closed-chain-derivatives.md``, specialised to
the planar mechanism of :mod:`excavator_pin.planar`: Pinocchio's
``computeRNEADerivatives`` for the tree, and the loop closure as Taylor series
in each stroke. Because the loops decouple per actuator (each passive joint is a
function ``g_p`` of one stroke; checked when the engine is built), with
``u = qa_dot``, ``w = qa_ddot`` and ``g1, g2, g3`` the first three derivatives
of the closed configuration along stroke j (``g1_j`` = column j of Phi)::

    v = Phi u,   a = Phi w + sum_j g2_j u_j^2
    dv/dqa_j = g2_j u_j,   da/dqa_j = g2_j w_j + g3_j u_j^2,   da/du_j = 2 g2_j u_j
    d tau_a/dqa_j = Phi^T (dtau_tree/dq g1_j + dtau_tree/dv dv/dqa_j + M da/dqa_j)
                    + e_j (g2_j . tau_tree)            (the d Phi^T / dqa_j term)

The tip force adds ``-Phi^T (f . d^2 p_tip / dq^2) Phi`` (the planar tip
Hessian). The results hold d tau_a / d qa, d u and d w as ``dtau_dqa``,
``dtau_dqa_dot`` and ``dtau_dqa_ddot``. The tests check every derivative
against finite differences.

Implementation: two compiled kernels (:mod:`excavator_pin.kernels`) do all of
the above but Pinocchio's ``computeRNEADerivatives`` (or ``rnea``), which runs
between them once per sample: the first checks the inputs, closes the loops
(closed form, :func:`planar_configuration`) and computes the state and the
closure series; the second projects and assembles the derivatives. They write
into two flat buffers, of which the result's arrays are views. The numpy
reference (:mod:`.reference`, the implementation the kernels replaced, with
:mod:`excavator_pin.planar`) runs instead with ``EXCAVATOR_PIN_KERNELS=0`` in
the environment; ``tests/test_kernels.py`` checks that both agree.

This module holds the entry points and the kernel flow; :mod:`.results` the
result types, :mod:`.engine` each model's Pinocchio data and kernel arrays,
:mod:`.inputs` the conversion and checks of the inputs.
"""

from __future__ import annotations

import os
from dataclasses import fields

import numpy as np
import pinocchio as pin

from ..closure import close_loops
from ..errors import ExcavatorPinError, LoopClosureError
from ..model import ExcavatorModel
from ..model import planar_configuration as _planar_configuration_numpy
from .engine import _GAP, _c, _Engine, _engine, _tree
from .inputs import ForceFunction, PayloadFunction, _inputs, _loads, _single_inputs, _validate
from .reference import _batch_numpy
from .results import DynamicsResult, DynamicsTrajectory

#: The compiled kernels (excavator_pin.kernels) do the closed-chain work; EXCAVATOR_PIN_KERNELS=0
#: in the environment selects the numpy reference instead (same results to round-off, slower).
_USE_KERNELS = os.environ.get("EXCAVATOR_PIN_KERNELS", "1") != "0"

__all__ = [
    "DynamicsResult",
    "DynamicsTrajectory",
    "ForceFunction",
    "PayloadFunction",
    "inverse_dynamics",
    "inverse_dynamics_trajectory",
]


def planar_configuration(model: ExcavatorModel, qa: np.ndarray) -> np.ndarray:
    """Closed-form tree configurations (N, nq) of (N, 4) qa: the compiled twin of
    :func:`excavator_pin.model.planar_configuration` (same values to round-off).

    Where the loops cannot close, the numpy version raises its error, which names the
    loop and the sample. :func:`_batch` closes the loops in its first kernel instead,
    unless this function has been replaced (as a test does).
    """
    if not _USE_KERNELS:
        return _planar_configuration_numpy(model, qa)
    eng = _engine(model)
    k = eng.kernels()
    QA = _c(qa)
    Q = np.empty((QA.shape[0], model.nq))
    if k.closed_form(QA, eng.fc, eng.mi, Q, eng.sf, eng.si) >= 0:
        return _planar_configuration_numpy(model, QA)  # raises
    return Q


_COMPILED_CLOSED_FORM = planar_configuration
#: DynamicsResult fields that are None without derivatives.
_RESULT_NO_DERIVATIVES = {f.name: None for f in fields(DynamicsResult) if f.name.startswith(("dtau_", "dstate_"))}


def inverse_dynamics_trajectory(
    model: ExcavatorModel,
    qa: np.ndarray,
    dqa: np.ndarray,
    ddqa: np.ndarray,
    *,
    payload: float | np.ndarray | PayloadFunction | None = None,
    tip_force: np.ndarray | ForceFunction | None = None,
    derivatives: bool = False,
) -> DynamicsTrajectory:
    """Projected inverse dynamics along a trajectory of N samples.

    The loop closure of all samples is solved in closed form and checked with
    the planar kinematics (a Newton polish with
    :func:`~excavator_pin.closure.close_loops` where a loop gap exceeds 1e-12 m);
    the tree's inverse dynamics is the compiled RNEA of :mod:`excavator_pin.kernels.rnea`
    (with derivatives: Pinocchio's ``computeRNEADerivatives`` and a unit-payload
    ``rnea`` per sample); the rest is done by the compiled kernels of
    :mod:`excavator_pin.kernels` (with ``EXCAVATOR_PIN_KERNELS=0`` in the
    environment: by the numpy reference, same results to round-off).

    Args:
        model: the excavator.
        qa: (N, 4) actuated positions: swing (rad), strokes (m).
        dqa: (N, 4) actuated velocities qa_dot (rad/s, m/s).
        ddqa: (N, 4) actuated accelerations qa_ddot (rad/s^2, m/s^2).
        payload: soil mass in the bucket (kg): a scalar, an (N,) array, or a
            :data:`PayloadFunction` of the bucket angle; None = 0.
        tip_force: soil force on the bucket tip in the arm plane (f_x, f_z) in
            N: a (2,) or (N, 2) array, or a :data:`ForceFunction` of the
            bucket state; None = no force.
        derivatives: also compute the analytic derivatives.

    Returns:
        A :class:`DynamicsTrajectory`.

    Raises:
        LoopClosureError: a sample is outside the stroke box or singular.
        ExcavatorPinError: inputs of the wrong shape or not finite.
    """
    eng = _engine(model)
    return _batch(eng, *_inputs(eng, qa, dqa, ddqa, payload, tip_force, _USE_KERNELS), derivatives)


def inverse_dynamics(
    model: ExcavatorModel,
    qa: np.ndarray,
    dqa: np.ndarray,
    ddqa: np.ndarray,
    *,
    payload: float | PayloadFunction | None = None,
    tip_force: np.ndarray | ForceFunction | None = None,
    derivatives: bool = False,
) -> DynamicsResult:
    """Projected inverse dynamics of one sample.

    Args:
        model: the excavator.
        qa: (4,) swing (rad), boom, arm, bucket strokes (m).
        dqa: (4,) actuated velocities qa_dot (rad/s, m/s).
        ddqa: (4,) actuated accelerations qa_ddot (rad/s^2, m/s^2).
        payload: soil mass in the bucket (kg), or a :data:`PayloadFunction`; None = 0.
        tip_force: (2,) soil force on the bucket tip (f_x, f_z) in the arm plane
            (N), or a :data:`ForceFunction`; None = no force.
        derivatives: also compute analytic derivatives.

    Returns:
        A :class:`DynamicsResult` (see :class:`DynamicsTrajectory` for fields).
    """
    eng = _engine(model)
    inputs = _single_inputs(eng, qa, dqa, ddqa, payload, tip_force) if _USE_KERNELS else None
    if inputs is None:
        payload = payload if payload is None or callable(payload) else np.array([payload], float)
        tip_force = tip_force if tip_force is None or callable(tip_force) else np.asarray(tip_force, float)[None]
        arrays = []
        for name, x in (("qa", qa), ("dqa", dqa), ("ddqa", ddqa)):
            arr = np.asarray(x, dtype=float)
            if arr.shape != (model.na,):
                raise ExcavatorPinError(
                    f"{name} must have shape ({model.na},) for one sample, got {arr.shape} "
                    "(use inverse_dynamics_trajectory for (N, 4) arrays)"
                )
            arrays.append(arr[None])
        QA, DQA, DDQA, *rest = _inputs(eng, *arrays, payload, tip_force, _USE_KERNELS)
        inputs = (np.array((QA, DQA, DDQA)), *rest)
    return _one(eng, *inputs, derivatives)


_NONE1, _NONE3 = np.empty(0), np.empty((0, 2, 6))  # absent arrays for the kernels


def _view(buf: np.ndarray, field: tuple) -> np.ndarray:
    a, b, shape = field
    return buf[a:b].reshape(shape)


def _batch(
    eng: _Engine,
    QA: np.ndarray,
    DQA: np.ndarray,
    DDQA: np.ndarray,
    mass: np.ndarray,
    force: np.ndarray,
    payload_fn: PayloadFunction | None,
    force_fn: ForceFunction | None,
    deriv: bool,
) -> DynamicsTrajectory:
    """The inverse dynamics of validated inputs."""
    if not _USE_KERNELS:
        return _batch_numpy(eng, planar_configuration, QA, DQA, DDQA, mass, force, payload_fn, force_fn, deriv)
    kern = eng.kernels()
    N = QA.shape[0]
    lay, osize, ospec, wsize, wf, _ = eng.layout(N, deriv)
    out, work = np.empty(osize), np.empty(wsize)
    X = np.array((QA, DQA, DDQA))
    Q, unit = _front(eng, kern, X, mass, force, out, work, lay, wf, deriv)
    views = {name: out[a:b].reshape(shape) for name, a, b, shape in ospec}
    V, Acc = views["v"], views["a"]
    dm_dphi = df_ds = None
    if payload_fn is not None or force_fn is not None:
        state = views["bucket_state"]
        mass, force, dm_dphi, df_ds = _loads(state[:, 2].copy(), state.copy(), mass, force, payload_fn, force_fn)
        mass, force = _c(mass), _c(force)
    # ---- the tree's inverse dynamics, the projection and the derivatives ---------------------
    TR, DTQ, DTV, MM = _view(work, wf["TR"]), _NONE3, _NONE3, _NONE3
    if deriv:
        DTQ, DTV, MM = _view(work, wf["DTQ"]), _view(work, wf["DTV"]), _view(work, wf["MM"])
        _tree(eng, Q, V, Acc, mass, True, TR, DTQ, DTV, MM, None if unit else _view(work, wf["UNIT"]))
    else:
        _tree(eng, Q, V, Acc, mass, False, TR)
    _assemble(eng, kern, X, force, TR, DTQ, DTV, MM, dm_dphi, df_ds, out, work, lay, deriv)
    return DynamicsTrajectory(q=Q, payload=mass, tip_force=force, **views)


def _one(
    eng: _Engine,
    X: np.ndarray,
    mass: np.ndarray,
    force: np.ndarray,
    payload_fn: PayloadFunction | None,
    force_fn: ForceFunction | None,
    deriv: bool,
) -> DynamicsResult:
    """:func:`_batch` of one sample, ``X`` (3, 1, na) = (qa, qa_dot, qa_ddot), returning its :class:`DynamicsResult`."""
    if not _USE_KERNELS:
        ref = _batch_numpy(eng, planar_configuration, X[0], X[1], X[2], mass, force, payload_fn, force_fn, deriv)
        return ref.sample(0)
    kern = eng.kernels()
    lay, osize, _, wsize, wf, (vectors, matrices, scalars) = eng.layout(1, deriv)
    out, work = np.empty(osize), np.empty(wsize)
    # (_front and _assemble written out: a microsecond matters for one state)
    closed = planar_configuration is _COMPILED_CLOSED_FORM
    Q = np.empty((1, eng.nv)) if closed else _c(planar_configuration(eng.model, X[0]))
    unit = deriv and eng.compiled_unit
    series = 3 if deriv else 2
    status = kern.front(X, mass, force, Q, eng.fc, eng.mi, out, work, lay, series, unit, closed, eng.sf, eng.si)
    if status:
        _front_status(eng, kern, status, X, mass, force, Q, out, work, lay, wf, series, unit)
    views = {name: out[a:b] for name, a, b in vectors}
    for rows, a, b, w in matrices:
        block = out[a:b].reshape(-1, w)
        for name, sl in rows:
            views[name] = block[sl]
    dm_dphi = df_ds = None
    if payload_fn is not None or force_fn is not None:
        state = views["bucket_state"][None]
        mass, force, dm_dphi, df_ds = _loads(state[:, 2].copy(), state.copy(), mass, force, payload_fn, force_fn)
        mass, force = _c(mass), _c(force)
    # Pinocchio's own arrays go to the kernel as they are (valid until its next call)
    q, v, a, m = Q[0], views["v"], views["a"], float(mass[0])
    eng.set_payload(m)
    dm, dd = eng.dyn_model, eng.dyn_data
    pv = eng.pin_views
    if deriv:
        dtq, dtv, mm = pin.computeRNEADerivatives(dm, dd, q, v, a)
        TR, DTQ, DTV, MM = pv if pv is not None else (dd.tau[None], dtq[None], dtv[None], mm[None])
        if not unit:
            _view(work, wf["UNIT"])[0] = pin.rnea(eng.unit_model, eng.unit_data, q, v, a)
    else:
        tau = pin.rnea(dm, dd, q, v, a)
        TR, DTQ, DTV, MM = pv[0] if pv is not None else tau[None], _NONE3, _NONE3, _NONE3
    if dm_dphi is None and df_ds is None:
        kern.assemble(X, force, TR, DTQ, DTV, MM, eng.fc, eng.mi, _NONE1, _NONE3, out, work, lay, deriv, False, False,
                      eng.sf, eng.si)  # fmt: skip
    else:
        _assemble(eng, kern, X, force, TR, DTQ, DTV, MM, dm_dphi, df_ds, out, work, lay, deriv)
    for name, a in scalars:
        views[name] = float(out[a])
    views["q"], views["payload"], views["tip_force"], views["extra"] = q, m, force[0], {}
    if not deriv:
        views.update(_RESULT_NO_DERIVATIVES)
    res = object.__new__(DynamicsResult)  # the fields as they are, without the dataclass __init__ (a
    res.__dict__ = views  # microsecond per state; DynamicsResult has no __post_init__)
    return res


def _front(eng: _Engine, kern, X, mass, force, out, work, lay, wf, deriv) -> tuple:
    """The first kernel: checks, closed form and state. Raises on bad inputs; polishes with Newton.

    Returns ``(Q, unit)``: the closed configurations and whether the kernel computed the unit
    payload's forces.
    """
    closed = planar_configuration is _COMPILED_CLOSED_FORM
    Q = np.empty((X.shape[1], eng.nv)) if closed else _c(planar_configuration(eng.model, X[0]))
    unit = deriv and eng.compiled_unit
    series = 3 if deriv else 2
    status = kern.front(X, mass, force, Q, eng.fc, eng.mi, out, work, lay, series, unit, closed, eng.sf, eng.si)
    if status:
        _front_status(eng, kern, status, X, mass, force, Q, out, work, lay, wf, series, unit)
    return Q, unit


def _front_status(eng: _Engine, kern, status, X, mass, force, Q, out, work, lay, wf, series, unit) -> None:
    """After the first kernel: raise the error that names the bad input, or polish with Newton."""
    if status < 0:
        if status == -2:
            _validate(eng, X[0], X[1], X[2], mass, force, None, None)  # raises
            raise ExcavatorPinError("invalid inputs")  # pragma: no cover (the kernel and _validate agree)
        _planar_configuration_numpy(eng.model, X[0])  # raises
        raise LoopClosureError("the closed-form loop closure failed")  # pragma: no cover
    a, b, _ = wf["gap"]
    for k in np.flatnonzero(work[a:b] > _GAP):
        Q[k] = close_loops(eng.model, X[0, k], Q[k])  # Newton polish (rarely needed)
    kern.front(X, mass, force, Q, eng.fc, eng.mi, out, work, lay, series, unit, False, eng.sf, eng.si)


def _assemble(eng: _Engine, kern, X, force, TR, DTQ, DTV, MM, dm_dphi, df_ds, out, work, lay, deriv) -> None:
    """The last kernel: projection, hydraulic view and derivatives (with the loads' chain rule)."""
    chain_m, chain_f = dm_dphi is not None, df_ds is not None
    kern.assemble(
        X, force, TR, DTQ, DTV, MM, eng.fc, eng.mi, _c(dm_dphi) if chain_m else _NONE1,
        _c(df_ds) if chain_f else _NONE3, out, work, lay, deriv, chain_m, chain_f, eng.sf, eng.si,
    )  # fmt: skip
