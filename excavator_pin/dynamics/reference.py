"""The numpy reference of the closed-chain inverse dynamics (the implementation the kernels replaced).

It runs instead of the compiled kernels with ``EXCAVATOR_PIN_KERNELS=0`` in the
environment, on the numpy planar kinematics of :mod:`excavator_pin.planar`;
``tests/test_kernels.py`` checks that both give the same results to round-off.
The formulas are those of :mod:`excavator_pin.dynamics`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..closure import close_loops
from ..hydraulics import actuator_power, cylinder_pressures, pump_flows, swing_pressure, total_power
from ..model import ExcavatorModel
from ..planar import closure_series, forward, loop_residuals, point_jacobians, tip_hessian_terms
from .engine import _GAP, _Engine, _tree
from .inputs import ForceFunction, PayloadFunction, _loads
from .results import DynamicsTrajectory


def _batch_numpy(
    eng: _Engine,
    configuration: Callable[[ExcavatorModel, np.ndarray], np.ndarray],
    QA: np.ndarray,
    DQA: np.ndarray,
    DDQA: np.ndarray,
    mass: np.ndarray,
    force: np.ndarray,
    payload_fn: PayloadFunction | None,
    force_fn: ForceFunction | None,
    deriv: bool,
) -> DynamicsTrajectory:
    """The numpy reference of :func:`excavator_pin.dynamics._batch` (the kernels are tested against it).

    ``configuration`` gives the closed-form configurations (N, nq) of (N, na) qa
    (:func:`excavator_pin.dynamics.planar_configuration`); the rest as ``_batch``.
    """
    model, mech = eng.model, eng.mech
    N, nv, na, nc, nl = QA.shape[0], eng.nv, eng.na, eng.nc, eng.nl
    A, P = eng.A, eng.P
    # ---- state completion -----------------------------------------------------
    Q = configuration(model, QA).reshape(N, nv)
    kin = forward(mech, Q[None])
    gap = loop_residuals(mech, kin["points"])[:, 0]  # (nc, N)
    polish = np.flatnonzero(np.max(np.abs(gap), axis=0) > _GAP)
    if polish.size:
        for k in polish:
            Q[k] = close_loops(model, QA[k], Q[k])  # Newton polish (rarely needed)
        kin = forward(mech, Q[None])
    Jall = point_jacobians(mech, kin)  # (N, nf, 2, nv) in upper-structure axes
    Jc = (Jall[:, :nl] - Jall[:, nl : 2 * nl]).reshape(N, nc, nv)
    J_tip = Jall[:, 2 * nl]  # (N, 2, nv)
    tip = kin["points"][2 * nl, :, 0].T
    Jp_inv = np.linalg.inv(Jc[:, :, P])
    Phi = np.zeros((N, nv, na))
    Phi[:, A, np.arange(na)] = 1.0
    Phi[:, P] = -Jp_inv @ Jc[:, :, A]
    G = closure_series(mech, Q, Phi, Jp_inv, 3 if deriv else 2)  # d^k q / d qa_j^k, k = 2 (, 3)
    V = (Phi @ DQA[:, :, None])[..., 0]
    # q_ddot = Phi qa_ddot + Phi_dot qa_dot, and Phi_dot qa_dot = sum_j g''_j qa_dot_j^2
    Acc = (Phi @ DDQA[:, :, None] + G[0] @ (DQA**2)[:, :, None])[..., 0]
    c = eng.angle_row
    phi = Q @ c
    phi -= 2 * np.pi * np.round(phi / (2 * np.pi))
    state = np.column_stack([tip, phi, (J_tip @ V[:, :, None])[..., 0], V @ c])
    mass, force, dm_dphi, df_ds = _loads(phi, state, mass, force, payload_fn, force_fn)
    # ---- tree inverse dynamics ---------------------------------------------------
    TR = np.empty((N, nv))
    if deriv:
        DTQ, DTV, MM, UNIT = (np.empty((N, nv, nv)), np.empty((N, nv, nv)), np.empty((N, nv, nv)), np.empty((N, nv)))
        _tree(eng, Q, V, Acc, mass, True, TR, DTQ, DTV, MM, UNIT)
    else:
        _tree(eng, Q, V, Acc, mass, False, TR, compiled=False)  # Pinocchio's rnea, not the kernel
    tau_tree = TR - (np.swapaxes(J_tip, 1, 2) @ force[:, :, None])[..., 0]
    PhiT = Phi.transpose(0, 2, 1)
    tau_a = (PhiT @ tau_tree[:, :, None])[..., 0]
    lam = (np.swapaxes(Jp_inv, 1, 2) @ tau_tree[:, P, None])[..., 0]
    p_head, p_rod = cylinder_pressures(model, tau_a[:, 1:])
    res = DynamicsTrajectory(
        qa=QA.copy(),
        dqa=DQA.copy(),
        ddqa=DDQA.copy(),
        q=Q,
        v=V,
        a=Acc,
        tau_a=tau_a,
        tau_tree=tau_tree,
        lam=lam,
        payload=mass,
        tip_force=force,
        p_head=p_head,
        p_rod=p_rod,
        p_swing=swing_pressure(model, tau_a[:, 0]),
        flow=pump_flows(model, DQA),
        power=actuator_power(tau_a, DQA),
        power_total=total_power(tau_a, DQA),
        bucket_state=state,
    )
    if not deriv:
        return res

    # ---- analytic derivatives -------------------------------------------------------
    # (the loops decouple per actuator, so q's second and third derivatives mix no actuators)
    MM = np.triu(MM) + np.transpose(np.triu(MM, 1), (0, 2, 1))
    G2, G3 = G
    dv_q = G2 * DQA[:, None, :]  # dv/dqa at fixed qa_dot: column j = g''_j qa_dot_j
    da_q = G2 * DDQA[:, None, :] + G3 * (DQA**2)[:, None, :]
    da_v = 2.0 * dv_q
    Hf, HV = tip_hessian_terms(mech, kin, force, V)
    DQ = PhiT @ ((DTQ - Hf) @ Phi + DTV @ dv_q + MM @ da_q)
    # d(Phi^T)/dqa_j tau_tree: only column j of Phi depends on qa_j
    ar = np.arange(na)
    DQ[:, ar, ar] += np.einsum("npj,np->nj", G2, tau_tree)
    DV = PhiT @ (DTV @ Phi + MM @ da_v)
    DA = PhiT @ MM @ Phi
    DM = (PhiT @ UNIT[:, :, None])[..., 0]
    DF = -(PhiT @ J_tip.transpose(0, 2, 1))
    DSQ = np.zeros((N, 6, na))
    DSV = np.zeros((N, 6, na))
    DSQ[:, 0:2] = J_tip @ Phi
    DSQ[:, 2] = c @ Phi
    DSQ[:, 3:5] = HV @ Phi + J_tip @ dv_q
    DSQ[:, 5] = c @ dv_q
    DSV[:, 3:5] = DSQ[:, 0:2]
    DSV[:, 5] = DSQ[:, 2]
    # chain rule through a state-dependent payload and soil force
    if dm_dphi is not None:
        DQ = DQ + DM[:, :, None] * (dm_dphi[:, None] * DSQ[:, 2])[:, None, :]
    if df_ds is not None:
        DQ = DQ + DF @ df_ds @ DSQ
        DV = DV + DF @ df_ds @ DSV
    res.dtau_dqa, res.dtau_dqa_dot, res.dtau_dqa_ddot = DQ, DV, DA
    res.dtau_dpayload, res.dtau_dforce = DM, DF
    res.dstate_dqa, res.dstate_dqa_dot = DSQ, DSV
    return res
