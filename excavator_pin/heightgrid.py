"""Interpolation of a height grid: cell look-up, bilinear and bicubic Hermite surfaces.

Units: m (grid coordinates and heights); slopes are dimensionless, second
derivatives in 1/m. The grid is rectilinear: strictly increasing axes ``gx``
(nx,) and ``gy`` (ny,), heights ``Z`` (ny, nx) with ``Z[j, i]`` at
``(gx[i], gy[j])`` (rows along y, as ``numpy.meshgrid``). Outside the grid the
surface continues flat at the edge height: the coordinates are clamped and
the derivatives across the border are 0.

A point ``v`` on an axis lies in cell ``i`` (``gx[i] <= v <= gx[i + 1]``) at
the local coordinate ``t = (v - gx[i]) / h_i`` in [0, 1], ``h_i = gx[i + 1] -
gx[i]``; ``k = 1 / h_i`` inside the grid (0 outside) turns d/dt into d/dx
(:func:`cell`).

* Bilinear (:func:`bilinear`): ``z = z00 + a t + b u + c t u`` on each cell
  with ``a = z10 - z00``, ``b = z01 - z00``, ``c = z11 - z10 - z01 + z00``.
  C0, never outside the cell's corner heights.
* Bicubic Hermite (:func:`bicubic`): the tensor product
  ``z = sum_ab H_a(t) C_ab H_b(u)`` of the cubic Hermite basis
  ``H = (2t^3 - 3t^2 + 1, 3t^2 - 2t^3, h (t^3 - 2t^2 + t), h (t^3 - t^2))``
  (value at 0 and 1, slope at 0 and 1 per unit of the coordinate,
  :func:`hermite_basis`) over the node data ``C`` = the heights, x slopes,
  y slopes and cross slopes of the cell's four corners. The node slopes
  (:func:`node_slopes`, :func:`cubic_nodes`) are three-point,
  ``f'_i = (h_i d_{i-1} + h_{i-1} d_i) / (h_{i-1} + h_i)`` with the divided
  differences ``d``, exact for quadratics, and 0 on the border nodes, so the
  surface is C1 everywhere including the join with the flat continuation.

Which to use, and why the cubic one is the default of a terrain grid, is in
:mod:`excavator_pin.terrain` (:class:`~excavator_pin.terrain.TerrainGrid`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["bicubic", "bilinear", "cell", "cubic_nodes", "hermite_basis", "node_slopes", "subdivide"]


def cell(axis: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cell of each coordinate on a grid axis.

    Args:
        axis: (n >= 2,) strictly increasing node coordinates (m).
        v: coordinates (m), any shape.

    Returns:
        ``(i, t, k)`` of the shape of ``v``: the cell index in [0, n - 2], the
        local coordinate t in [0, 1] (``v`` clamped to the axis), and
        ``dt/dv = 1 / h_i`` inside the axis range, 0 outside (1/m).
    """
    vc = np.clip(v, axis[0], axis[-1])
    i = np.clip(np.searchsorted(axis, vc, side="right") - 1, 0, axis.size - 2)
    step = axis[i + 1] - axis[i]
    inside = (v >= axis[0]) & (v <= axis[-1])
    return i, (vc - axis[i]) / step, np.where(inside, 1.0 / step, 0.0)


def bilinear(Z: np.ndarray, i, t, kx, j, u, ky, hessian: bool) -> tuple[np.ndarray, ...]:
    """Bilinear surface on the cells (i, j) at local (t, u) (from :func:`cell` on x and y).

    Args:
        Z: (ny, nx) node heights (m).
        i, t, kx: x cell, local coordinate and dt/dx (1/m).
        j, u, ky: y cell, local coordinate and du/dy (1/m).
        hessian: also return the second derivatives.

    Returns:
        ``(z, z_x, z_y)`` and with ``hessian`` also ``(z_xx, z_xy, z_yy)``
        (z_xx = z_yy = 0).
    """
    z00, z10, z01, z11 = Z[j, i], Z[j, i + 1], Z[j + 1, i], Z[j + 1, i + 1]
    a, b = z10 - z00, z01 - z00
    cxy = z11 - z10 - z01 + z00
    z = z00 + a * t + b * u + cxy * t * u
    out = (z, kx * (a + cxy * u), ky * (b + cxy * t))
    if not hessian:
        return out
    zero = np.zeros_like(z)
    return (*out, zero, kx * ky * cxy, zero.copy())


def node_slopes(a: np.ndarray, Z: np.ndarray, axis: int) -> np.ndarray:
    """Three-point slopes of Z along ``axis`` at the nodes ``a`` (exact for quadratics), 0 at both ends."""
    Zm = np.moveaxis(Z, axis, 0)
    h = np.diff(a).reshape(-1, *([1] * (Zm.ndim - 1)))
    d = np.diff(Zm, axis=0) / h
    out = np.zeros_like(Zm)
    out[1:-1] = (h[1:] * d[:-1] + h[:-1] * d[1:]) / (h[:-1] + h[1:])
    return np.moveaxis(out, 0, axis)


def cubic_nodes(gx: np.ndarray, gy: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """The node data of the bicubic surface: (4, ny, nx) heights, x slopes, y slopes, cross slopes."""
    fx = node_slopes(gx, Z, 1)
    return np.stack([Z, fx, node_slopes(gy, Z, 0), node_slopes(gy, fx, 0)])


def hermite_basis(t: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Cubic Hermite basis (value at 0, value at 1, slope at 0, slope at 1; slopes per unit of the
    coordinate, cell width h) and its first two derivatives in t: shape (3, 4, ...)."""
    t2, t3 = t * t, t * t * t
    one = np.ones_like(t)
    return np.array(
        [
            [2 * t3 - 3 * t2 + 1, 3 * t2 - 2 * t3, h * (t3 - 2 * t2 + t), h * (t3 - t2)],
            [6 * t2 - 6 * t, 6 * t - 6 * t2, h * (3 * t2 - 4 * t + 1), h * (3 * t2 - 2 * t)],
            [12 * t - 6 * one, 6 * one - 12 * t, h * (6 * t - 4), h * (6 * t - 2)],
        ]
    )


def bicubic(gx: np.ndarray, gy: np.ndarray, nodes: np.ndarray, i, t, kx, j, u, ky, hessian: bool):
    """Tensor-product cubic Hermite on the cells (i, j) at local (t, u) in [0, 1].

    Args:
        gx, gy: the grid axes (m).
        nodes: (4, ny, nx) node data from :func:`cubic_nodes`.
        i, t, kx: x cell, local coordinate and dt/dx (1/m), from :func:`cell`.
        j, u, ky: y cell, local coordinate and du/dy (1/m).
        hessian: also return the second derivatives.

    Returns:
        ``(z, z_x, z_y)`` and with ``hessian`` also ``(z_xx, z_xy, z_yy)``.
    """
    hx, hy = gx[i + 1] - gx[i], gy[j + 1] - gy[j]
    bx, by = hermite_basis(t, hx), hermite_basis(u, hy)  # (3, 4, ...): value, d/dt, d2/dt2 of the 4 functions
    # C[a, b]: a over (value at i, value at i+1, x slope at i, x slope at i+1), b the same in y
    ia = np.stack([i, i + 1, i, i + 1])
    jb = np.stack([j, j + 1, j, j + 1])
    kind = np.array([[0, 0, 2, 2], [0, 0, 2, 2], [1, 1, 3, 3], [1, 1, 3, 3]])  # z, fx, fy, fxy
    kind = kind.reshape(4, 4, *([1] * t.ndim))
    C = nodes[kind, jb[None], ia[:, None]]

    def comb(p, q):
        return np.einsum("a...,ab...,b...->...", bx[p], C, by[q])

    out = (comb(0, 0), kx * comb(1, 0), ky * comb(0, 1))
    if not hessian:
        return out
    return (*out, kx * kx * comb(2, 0), kx * ky * comb(1, 1), ky * ky * comb(0, 2))


def subdivide(a: np.ndarray, sub: int, lo: float, hi: float) -> np.ndarray:
    """The nodes a with sub - 1 extra points in each interval inside [lo, hi]."""
    f = np.arange(sub) / sub
    pts = [a[:-1, None] + f * np.diff(a)[:, None]]
    inside = (a[:-1] >= lo) & (a[1:] <= hi)
    extra = pts[0][inside].ravel()
    return np.unique(np.concatenate([a, extra]))
