"""Clamped B-spline trajectories: boundary conditions, time scaling, derivatives."""

from __future__ import annotations

import numpy as np
import pytest

from excavator_pin import ExcavatorPinError
from excavator_pin.spline import BoundaryConditions, SplineBasis, SplineTrajectory


def test_partition_of_unity_and_boundary_conditions(rng):
    b = SplineBasis(9, 5, np.linspace(0, 1, 21))
    np.testing.assert_allclose(b.B0.sum(axis=1), 1.0, atol=1e-12)
    bc = BoundaryConditions(
        rng.normal(size=3),
        rng.normal(size=3),
        rng.normal(size=3),
        rng.normal(size=3),
        rng.normal(size=3),
        rng.normal(size=3),
    )
    tf = 2.5
    C = b.full(rng.normal(size=(3, 3)), b.fixed_points(bc, tf))
    tr = SplineTrajectory(b.knots, 5, C, tf)
    q, v, a = tr.evaluate(np.array([0.0, tf]))
    np.testing.assert_allclose(q, [bc.q0, bc.q1], atol=1e-12)
    np.testing.assert_allclose(v, [bc.v0, bc.v1], atol=1e-11)
    np.testing.assert_allclose(a, [bc.a0, bc.a1], atol=1e-10)


def test_time_scaled_derivatives_against_finite_differences(rng):
    b = SplineBasis(10, 6, np.linspace(0, 1, 5))
    C = rng.normal(size=(10, 2))
    tr = SplineTrajectory(b.knots, 6, C, 3.0)
    t = np.array([0.4, 1.3, 2.2])
    h = 1e-6
    _, v, a = tr.evaluate(t)
    np.testing.assert_allclose(v, (tr.evaluate(t + h)[0] - tr.evaluate(t - h)[0]) / (2 * h), rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(a, (tr.evaluate(t + h)[1] - tr.evaluate(t - h)[1]) / (2 * h), rtol=1e-5, atol=1e-6)
    # the sampled basis agrees with the trajectory
    Q = b.B0 @ C
    np.testing.assert_allclose(Q, tr.evaluate(b.s * 3.0)[0], atol=1e-12)


def test_bad_sizes():
    with pytest.raises(ExcavatorPinError, match="degree"):
        SplineBasis(8, 3, np.linspace(0, 1, 5))
    with pytest.raises(ExcavatorPinError, match="control points"):
        SplineBasis(6, 5, np.linspace(0, 1, 5))


@pytest.mark.parametrize(("n", "k"), [(10, 5), (8, 5), (12, 6)])
def test_rate_hull_describes_the_derivative_and_bounds_every_combination_of_rates(rng, n, k):
    """The refined control points of dq/ds give back the derivative curve exactly (an independent route:
    SciPy's BSpline.derivative), and any fixed combination of rates stays below the same combination of
    them at every time; the bound tightens about as 1/sub^2."""
    from scipy.interpolate import BSpline

    from excavator_pin.spline import rate_hull

    b = SplineBasis(n, k, np.linspace(0, 1, 3))
    C = rng.normal(size=(n, 3))
    s = np.linspace(0.0, 1.0, 4001)
    dq = BSpline(b.knots, C, k).derivative(1)(s)
    gaps = []
    for sub in (1, 2, 4, 8, 16):
        H = rate_hull(b.knots, k, sub)
        P = H @ C
        assert H.shape == (n - 1 + (sub - 1) * (n - k), n)
        np.testing.assert_allclose(H.sum(axis=1), 0.0, atol=1e-9)  # a constant path has no rate
        # the same curve: ends interpolated (clamped), and the convex hull holds for random weights
        np.testing.assert_allclose(P[[0, -1]], dq[[0, -1]], rtol=1e-9, atol=1e-9)
        W = rng.normal(size=(20, 3))
        curve, hull = (dq @ W.T).max(axis=0), (P @ W.T).max(axis=0)
        assert np.all(curve <= hull + 1e-9)
        gaps.append(float(np.max(hull - curve) / np.max(np.abs(dq))))
    assert gaps[-1] < 0.02 and gaps[-1] < gaps[-2] < gaps[-3]
    assert gaps[-2] / gaps[-1] > 2.5  # close to 4 per halving of the pieces


def test_rate_hull_refuses_zero_pieces():
    from excavator_pin.spline import rate_hull

    with pytest.raises(ExcavatorPinError, match="sub"):
        rate_hull(SplineBasis(10, 5, np.linspace(0, 1, 3)).knots, 5, 0)


def test_bases_on_one_grid_share_their_read_only_arrays():
    """Every problem on a grid builds its basis (a polish: 8 per cycle): one grid's arrays are computed once,
    shared and read-only, and equal SciPy's B-spline of the unit control points and its derivatives there;
    another grid gets its own."""
    from scipy.interpolate import BSpline

    s = np.sort(np.concatenate([np.linspace(0.0, 1.0, 31), [0.123, 0.777]]))
    a, b = SplineBasis(12, 5, s), SplineBasis(12, 5, s.copy())
    assert a.B0 is b.B0 and a.B1 is b.B1 and a.B2 is b.B2 and a.knots is b.knots
    for arr in (a.B0, a.B1, a.B2, a.s, a.knots):
        with pytest.raises(ValueError):
            arr[0] = 1.0
    other = SplineBasis(12, 5, np.linspace(0.0, 1.0, 61))
    assert other.B0.shape == (61, 12) and other.B0 is not a.B0
    spl = BSpline(a.knots, np.eye(12), 5)
    for B, d in ((a.B0, 0), (a.B1, 1), (a.B2, 2)):
        np.testing.assert_allclose(B, np.nan_to_num(spl.derivative(d)(s) if d else spl(s)), atol=1e-12)
    np.testing.assert_allclose(a.B0.sum(axis=1), 1.0, atol=1e-12)  # a partition of unity
