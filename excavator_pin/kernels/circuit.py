"""The steady-state hydraulic circuit, compiled: the twin of the numpy reference
:func:`excavator_pin.circuit._evaluate` and :func:`~excavator_pin.circuit._rows` (the same formulas in the
same order of operations; ``tests/test_circuit.py`` checks the two against each other to round-off: numpy's
vectorised exp / tanh / log and the C library's differ in the last bit).

One pass per sample, forward-mode derivatives as 4-tuples ``(value, d0, d1, d2)``: a cylinder's quantities
with respect to its own effort, rate and stroke, the swing's to its torque and rate (d2 = 0); the pumps combine
them in the 12 channels of :mod:`excavator_pin.circuit` (tau_a 0..3, qa_dot 4..7, qa 8..11). The parameters
come packed by :func:`excavator_pin.circuit._pack`: one float array ``P`` (offsets ``C_*`` below) and two
0/1 matrices (the pumps feeding each function; the functions fed only by each pump set of Hall's rows).

Compiled (or loaded from numba's on-disk cache) on first use by :func:`get`, announced by a log warning when
the cache is cold (about 40 s on the 2-core development machine under load, once; a warm load takes well
under a second). Like every kernel of this package its cache is keyed to all the kernel sources
(:mod:`.jit`). Units: SI (Pa, m^3/s, N, N m, m/s, rad/s).
"""

from __future__ import annotations

import logging
import math
import threading

import numba
import numpy as np

from .jit import compiled, prepare

log = logging.getLogger(__name__)

#: seconds a cold compile of the circuit kernel takes (2-core machine, loaded), for the log message
COLD_COMPILE_SECONDS = 40

# offsets into P (per-cylinder entries take 3 slots: boom, arm, bucket)
C_AH, C_AR, C_STROKE, C_FC, C_VISC, C_RHO_EXT, C_RHO_RET = 0, 3, 6, 9, 12, 15, 18
C_K, C_KC, C_PRET, C_DPR, C_SRATIO, C_SVEL, C_CUSH, C_CUT = 21, 22, 23, 24, 25, 26, 27, 28
C_VR, C_SWC, C_SWV, C_ETAM, C_QACT, C_MARGIN, C_MAIN, C_PORT = 29, 30, 31, 32, 33, 34, 35, 36
C_SWREL, C_QMAX, C_W = 37, 38, 39
C_SPOOL = 40  # 7 functions
C_EPS = 47  # V_EPS, Q_EPS, W_EPS, W_DIR, P_EPS, LSE_SCALE
N_PARAMS = 53
#: state columns per sample: p_head, p_rod, p_main (3 each), then per function (7 each): flow, regen, tank,
#: p_out, p_in; friction (4), swing_dp, swing_high, then the pump pressures
S_PHEAD, S_PROD, S_PMAIN, S_FLOW, S_REGEN, S_TANK, S_POUT, S_PIN = 0, 3, 6, 9, 16, 23, 30, 37
S_FRIC, S_DP, S_HIGH, S_PUMP = 44, 48, 49, 50


@compiled
def _add(x, y):
    return (x[0] + y[0], x[1] + y[1], x[2] + y[2], x[3] + y[3])


@compiled
def _sub(x, y):
    return (x[0] - y[0], x[1] - y[1], x[2] - y[2], x[3] - y[3])


@compiled
def _addc(x, c):
    return (x[0] + c, x[1], x[2], x[3])


@compiled
def _subc(x, c):
    return (x[0] - c, x[1], x[2], x[3])


@compiled
def _rsubc(c, x):
    return (c - x[0], -x[1], -x[2], -x[3])


@compiled
def _neg(x):
    return (-x[0], -x[1], -x[2], -x[3])


@compiled
def _mul(x, y):
    return (x[0] * y[0], x[1] * y[0] + y[1] * x[0], x[2] * y[0] + y[2] * x[0], x[3] * y[0] + y[3] * x[0])


@compiled
def _mulc(x, c):
    return (x[0] * c, x[1] * c, x[2] * c, x[3] * c)


@compiled
def _div(x, y):
    inv = 1.0 / y[0]
    r = x[0] * inv
    return (r, (x[1] - y[1] * r) * inv, (x[2] - y[2] * r) * inv, (x[3] - y[3] * r) * inv)


@compiled
def _divc(x, c):
    return (x[0] / c, x[1] / c, x[2] / c, x[3] / c)


@compiled
def _sq(x):
    t = 2 * x[0]
    return (x[0] ** 2, t * x[1], t * x[2], t * x[3])


@compiled
def _sqrt(x):
    r = math.sqrt(x[0])
    t = 2 * r
    return (r, x[1] / t, x[2] / t, x[3] / t)


@compiled
def _exp(x):
    e = math.exp(x[0])
    return (e, x[1] * e, x[2] * e, x[3] * e)


@compiled
def _tanh(x):
    t = math.tanh(x[0])
    d = 1 - t**2
    return (t, x[1] * d, x[2] * d, x[3] * d)


@compiled
def _pos(x, eps):
    return _mulc(_add(x, _sqrt(_addc(_sq(x), eps**2))), 0.5)


@compiled
def _sabs(x, eps):
    return _sqrt(_addc(_sq(x), eps**2))


@compiled
def _smax0(a, eps):
    return _addc(_pos(_subc(a, 0.0), eps), 0.0)


@compiled
def _step(x, e2):
    """The smooth step with the squared width ``e2``."""
    return _mulc(_addc(_div(x, _sqrt(_addc(_sq(x), e2))), 1.0), 0.5)


@compiled
def _put(G, m, k, x, cols):
    for j in range(3):
        if cols[j] >= 0:
            c = cols[j]
            G[c >> 2, m, k, c & 3] = x[1 + j]


@compiled
def _circuit(tau, v, q, has_q, P, feeds, sets, set_size, derivatives, R, G, S, PG, QF):
    """Rows ``R`` (M, K), their derivatives ``G`` (3, M, K, 4) (d / d tau_a, d / d qa_dot, d / d qa: the
    12 channels in three contiguous blocks; zeros on entry; untouched unless ``derivatives``) and the
    state ``S`` (M, 50 + pumps) of M samples; on request (an output with M rows, else one with 0 rows,
    untouched) the pump pressures' derivatives ``PG`` (M, pumps, 12) and
    each function's pump flow with its local derivatives ``QF`` (M, 7, 4: value, d effort, d rate,
    d stroke), which the engine power needs (:mod:`.energy`).

    tau, v, q: (M, 4) efforts (N m, N), rates (rad/s, m/s), positions (rad, m); has_q: cushioning on.
    feeds: (pumps, 7) 1 where pump j feeds function f; sets: (nS, 7) 1 where function f is fed only by
    pumps of set s; set_size: (nS,) pumps in each set.
    """
    M = tau.shape[0]
    npump = feeds.shape[0]
    nS = sets.shape[0]
    want_pg = PG.shape[0] > 0
    want_qf = QF.shape[0] > 0
    V_EPS, Q_EPS, W_EPS, W_DIR, P_EPS, LSE = (
        P[C_EPS],
        P[C_EPS + 1],
        P[C_EPS + 2],
        P[C_EPS + 3],
        P[C_EPS + 4],
        P[C_EPS + 5],
    )
    k, kc, p_ret, dpr = P[C_K], P[C_KC], P[C_PRET], P[C_DPR]
    cut = P[C_CUT]
    any_ext = P[C_RHO_EXT] > 0 or P[C_RHO_EXT + 1] > 0 or P[C_RHO_EXT + 2] > 0
    any_ret = P[C_RHO_RET] > 0 or P[C_RHO_RET + 1] > 0 or P[C_RHO_RET + 2] > 0
    cushion = has_q and P[C_CUSH] > 0
    zero = (0.0, 0.0, 0.0, 0.0)
    # per sample: the functions' flow and inlet pressure (value, 3 local derivatives) and their actuator
    Qf = np.zeros((7, 4))
    Pin = np.zeros((7, 4))
    act = np.array([1, 1, 2, 2, 3, 3, 0])
    cols = np.zeros((4, 3), dtype=np.int64)
    cols[0, 0], cols[0, 1], cols[0, 2] = 0, 4, -1  # the swing: 2 channels (no third)
    for i in range(3):
        cols[i + 1, 0], cols[i + 1, 1], cols[i + 1, 2] = 1 + i, 5 + i, 9 + i
    pump_g = np.zeros((npump, 12))
    pump_v = np.zeros(npump)
    dg = np.zeros(12)
    psum_g = np.zeros(12)
    vals = np.zeros(8)
    terms_g = np.zeros((7, 4))
    for m in range(M):
        for i in range(3):
            Ah, Ar = P[C_AH + i], P[C_AR + i]
            F = (tau[m, i + 1], 1.0, 0.0, 0.0)
            vel = (v[m, i + 1], 0.0, 1.0, 0.0)
            si = (q[m, i + 1] if has_q else 0.0, 0.0, 0.0, 1.0)
            fc = P[C_FC + i]
            fs = P[C_SRATIO] * fc
            vs = P[C_SVEL]
            fr = _add(
                _mul(_addc(_mulc(_exp(_neg(_sq(_divc(vel, vs)))), fs - fc), fc), _tanh(_divc(vel, 0.5 * vs))),
                _mulc(vel, P[C_VISC + i]),
            )
            Fh = _add(F, fr)
            vp = _pos(vel, Q_EPS)
            vn = _pos(_neg(vel), Q_EPS)
            sig = _step(vel, V_EPS**2)
            if cushion:
                St = P[C_STROKE + i]
                Lc = P[C_CUSH] * St
                e2 = (0.25 * Lc) ** 2
                c_ext = _step(_subc(si, St - 0.5 * Lc), e2)
                c_ret = _step(_rsubc(0.5 * Lc, si), e2)
            else:
                c_ext = zero
                c_ret = zero
            # extension
            b_ext = _addc(_mul(_mulc(_addc(_mulc(c_ext, kc), 1.0), k), _sq(_mulc(vp, Ar))), p_ret)
            rho = P[C_RHO_EXT + i]
            if any_ext and rho > 0:
                p_h0 = _divc(_add(Fh, _mulc(b_ext, Ar)), Ah)
                gate = _step(_rsubc(cut, p_h0), (0.05 * cut) ** 2)  # the rod at p_h + dpr while open
                p_out_ext = _add(_mul(_rsubc(1.0, gate), b_ext), _mulc(gate, dpr))
                p_h_raw = _div(_add(Fh, _mulc(p_out_ext, Ar)), _rsubc(Ah, _mulc(gate, Ar)))
                g = _mulc(gate, rho)  # the regenerated share of the rod's flow
            else:
                g = zero
                p_h_raw = _divc(_add(Fh, _mulc(b_ext, Ar)), Ah)
            p_h_ext = _smax0(p_h_raw, P_EPS)
            p_r_ext = _divc(_sub(_mulc(p_h_ext, Ah), Fh), Ar)
            fl_e = _mul(_rsubc(Ah, _mulc(g, Ar)), vp)
            rg_e = _mul(_mulc(g, Ar), vp)
            tk_e = _mul(_mulc(_rsubc(1.0, g), Ar), vp)
            # retraction
            b_ret = _addc(_mul(_mulc(_addc(_mulc(c_ret, kc), 1.0), k), _sq(_mulc(vn, Ah))), p_ret)
            p_r_ret = _smax0(_divc(_sub(_mulc(b_ret, Ah), Fh), Ar), P_EPS)
            p_h_ret = _divc(_add(Fh, _mulc(p_r_ret, Ar)), Ah)
            if any_ret:
                g = _mulc(_step(_subc(_sub(p_h_ret, p_r_ret), dpr), 0.5e6**2), P[C_RHO_RET + i])
            else:
                g = zero
            fl_r = _mul(_mulc(_rsubc(1.0, g), Ar), vn)
            rg_r = _mul(_mulc(g, Ar), vn)
            tk_r = _sub(_mulc(vn, Ah), _mul(_mulc(g, Ar), vn))
            osig = _rsubc(1.0, sig)
            p_head = _add(_mul(sig, p_h_ext), _mul(osig, p_h_ret))
            p_rod = _add(_mul(sig, p_r_ext), _mul(osig, p_r_ret))
            p_main = _add(_mul(sig, p_h_ext), _mul(osig, p_r_ret))
            fe, fq = 2 * i, 2 * i + 1
            for j in range(4):
                Qf[fe, j], Qf[fq, j] = fl_e[j], fl_r[j]
                Pin[fe, j], Pin[fq, j] = p_h_ext[j], p_r_ret[j]
            S[m, S_PHEAD + i], S[m, S_PROD + i], S[m, S_PMAIN + i] = p_head[0], p_rod[0], p_main[0]
            S[m, S_FLOW + fe], S[m, S_FLOW + fq] = fl_e[0], fl_r[0]
            S[m, S_REGEN + fe], S[m, S_REGEN + fq] = rg_e[0], rg_r[0]
            S[m, S_TANK + fe], S[m, S_TANK + fq] = tk_e[0], tk_r[0]
            S[m, S_POUT + fe], S[m, S_POUT + fq] = p_r_ext[0], p_h_ret[0]
            S[m, S_PIN + fe], S[m, S_PIN + fq] = p_h_ext[0], p_r_ret[0]
            S[m, S_FRIC + 1 + i] = fr[0]
            # rows: main relief (i), port reliefs (3 + 2 i, 4 + 2 i)
            r_main = _divc(_addc(p_main, P[C_MARGIN]), P[C_MAIN])
            r_head = _divc(p_head, P[C_PORT])
            r_rod = _divc(p_rod, P[C_PORT])
            R[m, i], R[m, 3 + 2 * i], R[m, 4 + 2 * i] = r_main[0], r_head[0], r_rod[0]
            if derivatives:
                _put(G, m, i, r_main, cols[i + 1])
                _put(G, m, 3 + 2 * i, r_head, cols[i + 1])
                _put(G, m, 4 + 2 * i, r_rod, cols[i + 1])
        # swing motor
        Vr = P[C_VR]
        Ts = (tau[m, 0], 1.0, 0.0, 0.0)
        w = (v[m, 0], 0.0, 1.0, 0.0)
        fsw = _add(_mulc(_tanh(_divc(w, 0.02)), P[C_SWC]), _mulc(w, P[C_SWV]))
        dp = _divc(_add(Ts, fsw), Vr)
        q_sw = _divc(_mulc(_sabs(w, W_EPS), Vr), P[C_ETAM])
        b_sw = _addc(_mulc(_sq(q_sw), k), p_ret)
        high = _add(b_sw, _sabs(dp, P_EPS))
        drive = _add(b_sw, _pos(_mul(dp, _div(w, _sqrt(_addc(_sq(w), W_DIR**2)))), P_EPS))
        for j in range(4):
            Qf[6, j], Pin[6, j] = q_sw[j], drive[j]
        if want_qf:
            for f in range(7):
                for j in range(4):
                    QF[m, f, j] = Qf[f, j]
        S[m, S_FLOW + 6], S[m, S_REGEN + 6], S[m, S_TANK + 6] = q_sw[0], 0.0, q_sw[0]
        S[m, S_POUT + 6], S[m, S_PIN + 6] = b_sw[0], drive[0]
        S[m, S_FRIC], S[m, S_DP], S[m, S_HIGH] = fsw[0], dp[0], high[0]
        r_sw = _divc(high, P[C_SWREL])
        R[m, 9] = r_sw[0]
        if derivatives:
            G[0, m, 9, 0], G[1, m, 9, 0] = r_sw[1], r_sw[2]
        # spool flows
        for f in range(7):
            Q = (Qf[f, 0], Qf[f, 1], Qf[f, 2], Qf[f, 3])
            r = _divc(Q, P[C_SPOOL + f])
            R[m, 10 + f] = r[0]
            if derivatives:
                _put(G, m, 10 + f, r, cols[act[f]])
        # pumps: smooth maximum of the active functions' inlet pressure + margin
        margin = P[C_MARGIN]
        qa2 = P[C_QACT] ** 2
        for j in range(npump):
            vals[0] = margin
            mx = margin
            n = 1
            for f in range(7):
                if feeds[j, f]:
                    Q = (Qf[f, 0], Qf[f, 1], Qf[f, 2], Qf[f, 3])
                    pin = (Pin[f, 0], Pin[f, 1], Pin[f, 2], Pin[f, 3])
                    a = _div(_sq(Q), _addc(_sq(Q), qa2))
                    t = _mul(a, _addc(pin, margin))
                    vals[n] = t[0]
                    for c in range(4):
                        terms_g[f, c] = t[c]
                    mx = max(mx, t[0])
                    n += 1
            tot = 0.0
            for r in range(n):
                tot += math.exp((vals[r] - mx) / LSE)
            pump_v[j] = mx + LSE * math.log(tot)
            S[m, S_PUMP + j] = pump_v[j]
            if derivatives or want_pg:
                pump_g[j, :] = 0.0
                for f in range(7):
                    if feeds[j, f]:
                        wt = math.exp((terms_g[f, 0] - mx) / LSE) / tot
                        cf = cols[act[f]]
                        for c in range(3):
                            if cf[c] >= 0:
                                pump_g[j, cf[c]] += wt * terms_g[f, 1 + c]
                if want_pg:
                    for c in range(12):
                        PG[m, j, c] = pump_g[j, c]
        # Hall's rows: flow and torque per pump set
        psum = pump_v[0]
        for j in range(1, npump):
            psum = psum + pump_v[j]
        if derivatives:
            psum_g[:] = pump_g[0]
            for j in range(1, npump):
                for c in range(12):
                    psum_g[c] = psum_g[c] + pump_g[j, c]
        for s in range(nS):
            d = 0.0
            if derivatives:
                dg[:] = 0.0
            for f in range(7):
                if sets[s, f]:
                    d = d + Qf[f, 0]
                    if derivatives:
                        cf = cols[act[f]]
                        for c in range(3):
                            if cf[c] >= 0:
                                dg[cf[c]] = dg[cf[c]] + Qf[f, 1 + c]
            cq = set_size[s] * P[C_QMAX]
            cw = set_size[s] * P[C_W]
            R[m, 17 + s] = d / cq
            R[m, 17 + nS + s] = psum * d / cw
            if derivatives:
                for c in range(12):
                    G[c >> 2, m, 17 + s, c & 3] = dg[c] / cq
                    G[c >> 2, m, 17 + nS + s, c & 3] = (psum_g[c] * d + dg[c] * psum) / cw


_lock = threading.Lock()
_ready = None


def get():
    """The compiled circuit kernel (compiled or loaded from the cache on first use; thread-safe, one
    signature: another argument type raises instead of compiling)."""
    global _ready
    if _ready is None:
        with _lock:
            if _ready is None:
                nt = numba.types
                f1, f2, f3 = nt.float64[::1], nt.float64[:, ::1], nt.float64[:, :, ::1]
                i1, i2, b1 = nt.int64[::1], nt.int64[:, ::1], nt.boolean
                f4 = nt.float64[:, :, :, ::1]
                signature = nt.void(f2, f2, f2, b1, f1, i2, i2, i1, b1, f2, f4, f2, f3, f3)
                prepare("circuit kernel", {_circuit: signature}, COLD_COMPILE_SECONDS, log)
                _ready = _circuit
    return _ready
