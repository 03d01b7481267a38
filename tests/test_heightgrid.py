"""Height-grid interpolation: cells, node slopes, Hermite basis and bicubic derivatives against independent routes."""

from __future__ import annotations

import numpy as np

from excavator_pin.heightgrid import bicubic, bilinear, cell, cubic_nodes, hermite_basis, node_slopes


def test_cell_clamps_outside_and_scales_inside():
    axis = np.array([-2.0, 0.0, 0.5, 3.0])
    i, t, k = cell(axis, np.array([-5.0, -2.0, 0.25, 1.75, 3.0, 7.0]))
    np.testing.assert_array_equal(i, [0, 0, 1, 2, 2, 2])
    np.testing.assert_allclose(t, [0.0, 0.0, 0.5, 0.5, 1.0, 1.0])
    np.testing.assert_allclose(k, [0.0, 0.5, 2.0, 0.4, 0.4, 0.0])


def test_node_slopes_are_exact_for_quadratics_inside_and_zero_on_the_border(rng):
    a = np.sort(rng.uniform(-5.0, 5.0, 9))
    z = 0.3 * a * a - 1.2 * a + 0.7
    s = node_slopes(a, np.tile(z, (3, 1)), 1)
    np.testing.assert_allclose(s[:, 1:-1], np.tile(0.6 * a[1:-1] - 1.2, (3, 1)), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(s[:, [0, -1]], 0.0)


def test_hermite_basis_interpolates_a_cubic_and_its_derivatives_match_finite_differences(rng):
    h = 1.7
    c = rng.normal(size=4)

    def p(x):  # a cubic in the physical coordinate x = h t
        return c[0] + c[1] * x + c[2] * x**2 + c[3] * x**3

    def dp(x):
        return c[1] + 2 * c[2] * x + 3 * c[3] * x**2

    t = rng.uniform(0.0, 1.0, 20)
    B = hermite_basis(t, np.full_like(t, h))
    data = np.array([p(0.0), p(h), dp(0.0), dp(h)])
    np.testing.assert_allclose(data @ B[0], p(h * t), rtol=1e-12, atol=1e-12)
    eps = 1e-6
    fd1 = (hermite_basis(t + eps, h) - hermite_basis(t - eps, h))[0] / (2 * eps)
    fd2 = (hermite_basis(t + eps, h) - hermite_basis(t - eps, h))[1] / (2 * eps)
    np.testing.assert_allclose(B[1], fd1, atol=1e-7)
    np.testing.assert_allclose(B[2], fd2, atol=1e-7)


def _surface(gx, gy, Z, x, y, cubic, hessian=True):
    i, t, kx = cell(gx, x)
    j, u, ky = cell(gy, y)
    if cubic:
        return bicubic(gx, gy, cubic_nodes(gx, gy, Z), i, t, kx, j, u, ky, hessian)
    return bilinear(Z, i, t, kx, j, u, ky, hessian)


def test_grid_surfaces_derivatives_against_finite_differences(rng):
    gx, gy = np.sort(rng.uniform(-6.0, 6.0, 7)), np.sort(rng.uniform(-4.0, 4.0, 6))
    Z = rng.normal(size=(6, 7))
    x, y = rng.uniform(gx[0], gx[-1], 40), rng.uniform(gy[0], gy[-1], 40)
    eps = 1e-6
    for cubic in (True, False):
        _, zx, zy, zxx, zxy, zyy = _surface(gx, gy, Z, x, y, cubic)
        px, mx = _surface(gx, gy, Z, x + eps, y, cubic), _surface(gx, gy, Z, x - eps, y, cubic)
        py, my = _surface(gx, gy, Z, x, y + eps, cubic), _surface(gx, gy, Z, x, y - eps, cubic)
        np.testing.assert_allclose(zx, (px[0] - mx[0]) / (2 * eps), atol=1e-6)
        np.testing.assert_allclose(zy, (py[0] - my[0]) / (2 * eps), atol=1e-6)
        np.testing.assert_allclose(zxx, (px[1] - mx[1]) / (2 * eps), atol=1e-5)
        np.testing.assert_allclose(zxy, (py[1] - my[1]) / (2 * eps), atol=1e-5)
        np.testing.assert_allclose(zyy, (py[2] - my[2]) / (2 * eps), atol=1e-5)
        # through every node
        X, Y = np.meshgrid(gx, gy)
        np.testing.assert_allclose(_surface(gx, gy, Z, X, Y, cubic, hessian=False)[0], Z, atol=1e-12)
