"""The ground as a world-fixed surface z(x, y), and its section in the arm plane.

Units: m, rad. World coordinates are those of the machine's root frame: origin
on the swing axis at the track bottom, x forward at swing 0, y to the left,
z up. The upper structure turns by the swing angle ``theta`` about z, so a
point at (signed) radius ``r`` in the arm plane lies at world
``(x, y) = (r cos theta, r sin theta)``. The terrain does not turn with the
swing: a slope that rises in front of the machine falls behind it.

* :class:`Terrain`: a profile ``points`` (K, 2) of ``(s, z)``, s strictly
  increasing, linear between points and flat beyond them, along the world
  direction ``direction`` (rad from +x toward +y): ``s = x cos(direction) +
  y sin(direction)``, constant across. With ``direction = 0`` (the default),
  ``s`` is world x, so at swing 0 it is the arm-plane profile of before.
* :class:`TerrainGrid`: a height grid (e.g. a survey), ``z[i, j]`` at
  ``(x[j], y[i])`` (rows along y, as ``numpy.meshgrid``), through every node;
  outside the grid it continues flat at the edge height (x, y clamped).

Grid interpolation: ``"cubic"`` (default) is a tensor-product cubic Hermite
surface, C1 everywhere (the node slopes across the border are 0, so it joins
the flat continuation smoothly), with three-point node slopes (exact for
quadratics away from the border cells). ``"linear"`` is bilinear: C0, never
outside a cell's corner heights, and a grid sampled from a profile at its
break points has the profile's heights exactly. C1 is the default because
the planner checks the clearance on time samples: over a crest of a C0
surface the clearance has a kink whose minimum falls between samples and is
missed to first order (a lift over a 2.8 m spoil heap surveyed at 0.5 m:
bilinear, 16 mm below the clearance between two samples 0.046 s apart, the
dense re-check failed after two refinements; bicubic passes). The price is
an overshoot next to abrupt steps (up to about 7 % of the step, as
Catmull-Rom): use ``"linear"`` for walls and trenches. Profiles stay linear
(as before), so put profile break points close together around a crest. The
interpolation formulas are :mod:`excavator_pin.heightgrid`.

:meth:`TerrainSurface.surface` gives the height, gradient and Hessian at
world (x, y); :meth:`TerrainSurface.section` the section at a swing angle,
``h(r, theta)`` with ``dh/dr``, ``dh/dtheta``, ``d2h/dr2``, ``d2h/dr dtheta``;
:meth:`TerrainSurface.height` keeps the arm-plane call ``height(x) -> (z,
dz/dx)`` (at swing 0 unless given).

Script / result form (:func:`terrain_from_dict`, ``to_dict``): ``{"points":
[[s, z], ...], "direction": rad}``; ``{"grid": {"x": [...], "y": [...], "z":
[[...], ...]}, "interpolation": "cubic"}``; or ``{"file": "survey.csv"}``, a
CSV with a header ``x,y,z`` and one row per node (each (x, y) of the grid
exactly once, any order, ``#`` comment lines), with optional
``interpolation``. A bare list of points is a profile at direction 0 (older
results). Coordinates are in m from the swing axis (|x|, |y| <= 10 km),
heights in m from the track bottom (|z| <= 100 m): subtract the machine's
ground elevation from survey elevations.
"""

from __future__ import annotations

import csv
import math
import numbers
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ExcavatorPinError
from .heightgrid import bicubic, bilinear, cell, cubic_nodes, subdivide

__all__ = ["INTERPOLATIONS", "SoilError", "Terrain", "TerrainGrid", "TerrainSurface", "terrain_from_dict"]

#: interpolation schemes of a height grid
INTERPOLATIONS = ("cubic", "linear")

#: largest accepted |x|, |y| (m) and |z| (m): anything beyond is a unit or frame mistake
_MAX_XY = 1.0e4
_MAX_Z = 100.0


class SoilError(ExcavatorPinError):
    """Invalid soil parameters, terrain or soil file."""


class TerrainSurface:
    """A world-fixed ground surface z(x, y) (base of :class:`Terrain` and :class:`TerrainGrid`)."""

    def surface(self, x: np.ndarray, y: np.ndarray, *, hessian: bool = False) -> tuple[np.ndarray, ...]:
        """Height at world (x, y) and its derivatives.

        Args:
            x, y: world coordinates (m), broadcastable.
            hessian: also return the second derivatives.

        Returns:
            ``(z, z_x, z_y)`` (m, -, -), and with ``hessian`` also
            ``(z_xx, z_xy, z_yy)`` (1/m), each of the broadcast shape.
        """
        raise NotImplementedError

    def section(self, r: np.ndarray, swing: np.ndarray | float = 0.0, *, second: bool = False):
        """The surface in the arm plane at a swing angle.

        Args:
            r: signed radius along the arm plane (m), any shape.
            swing: swing angle theta (rad), broadcastable to ``r``.
            second: also return second derivatives.

        Returns:
            ``(h, dh/dr, dh/dtheta)`` (m, -, m/rad) of the broadcast shape, and
            with ``second`` also ``(d2h/dr2, d2h/dr dtheta)`` (1/m, 1/rad).
        """
        r, th = np.broadcast_arrays(np.asarray(r, dtype=float), np.asarray(swing, dtype=float))
        c, s = np.cos(th), np.sin(th)
        out = self.surface(r * c, r * s, hessian=second)
        z, zx, zy = out[:3]
        h_r = zx * c + zy * s
        h_t = r * (zy * c - zx * s)
        if not second:
            return z, h_r, h_t
        zxx, zxy, zyy = out[3:]
        h_rr = c * c * zxx + 2.0 * c * s * zxy + s * s * zyy
        h_rt = r * (s * c * (zyy - zxx) + (c * c - s * s) * zxy) + zy * c - zx * s
        return z, h_r, h_t, h_rr, h_rt

    def height(self, x: np.ndarray, swing: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Arm-plane height (m) and slope dz/dx at arm-plane x (any shape) and swing (rad, default 0)."""
        return self.section(x, swing)[:2]

    def depth(self, xz: np.ndarray, swing: np.ndarray | float = 0.0) -> np.ndarray:
        """Vertical depth of arm-plane points (..., 2) below the surface at a swing (m, positive below)."""
        xz = np.asarray(xz, dtype=float)
        return self.section(xz[..., 0], swing)[0] - xz[..., 1]

    def to_dict(self) -> dict:
        """The script / result form (see the module)."""
        raise NotImplementedError

    def mesh(self, half_size: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
        """A triangle mesh of the surface for drawing, fixed in the world.

        Its vertices lie on the surface at the profile's break points or the
        grid nodes (and cell centres), so it shows what the planner uses.

        Args:
            half_size: half the side of the square drawn around the swing axis
                (m); for a profile the square is aligned with its direction.

        Returns:
            vertices (n, 3) world (x, y, z) in m and faces (m, 3) vertex
            indices, counter-clockwise seen from above.
        """
        raise NotImplementedError

    @staticmethod
    def from_dict(raw, base: str | Path | None = None) -> TerrainSurface:
        """The terrain a script table or result entry describes (see :func:`terrain_from_dict`)."""
        return terrain_from_dict(raw, base)


@dataclass(frozen=True)
class Terrain(TerrainSurface):
    """A piecewise-linear profile along a world direction, constant across it.

    Attributes:
        points: (K, 2) profile points (s, z) in m with strictly increasing s;
            beyond the ends the surface continues flat.
        direction: world angle of the profile's s axis from +x toward +y (rad):
            ``s = x cos(direction) + y sin(direction)``.
    """

    points: np.ndarray
    direction: float = 0.0

    def __post_init__(self) -> None:
        p = _array(self.points, "points", 2, "a list of at least 2 [s, z] pairs (m)")
        if p.shape[1] != 2 or p.shape[0] < 2:
            raise SoilError(f"terrain points: expected at least 2 [s, z] pairs (m), got shape {p.shape}")
        _in_range(p[:, 0], "points s", _MAX_XY, "m along the profile from the swing axis")
        _in_range(p[:, 1], "points z", _MAX_Z, "m above the track bottom")
        _increasing(p[:, 0], "points: s", "points")
        d = self.direction
        if isinstance(d, bool) or not isinstance(d, numbers.Real) or not math.isfinite(d) or abs(d) > 2 * math.pi:
            raise SoilError(
                f"terrain direction = {d!r}: expected a finite angle in rad within [-2 pi, 2 pi] "
                "(world angle of the profile axis from +x toward +y; degrees given?)"
            )
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "direction", float(d))

    @classmethod
    def flat(cls, z: float = 0.0) -> Terrain:
        """Flat ground at height z (m)."""
        return cls(np.array([[-1.0e3, z], [1.0e3, z]]))

    def profile(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Profile height (m) and slope dz/ds at s (m, any shape)."""
        s = np.asarray(s, dtype=float)
        ps, pz = self.points[:, 0], self.points[:, 1]
        z = np.interp(s, ps, pz)
        i = np.clip(np.searchsorted(ps, s, side="right") - 1, 0, len(ps) - 2)
        slope = (pz[i + 1] - pz[i]) / (ps[i + 1] - ps[i])
        return z, np.where((s < ps[0]) | (s > ps[-1]), 0.0, slope)

    def section(self, r: np.ndarray, swing: np.ndarray | float = 0.0, *, second: bool = False):
        """The section (see :meth:`TerrainSurface.section`) in one compiled pass over the points
        (:mod:`excavator_pin.kernels.clearance`), the same numbers bit for bit."""
        from .kernels import clearance as kc

        r = np.asarray(r, dtype=float)
        th = np.asarray(swing, dtype=float)
        c, s = np.cos(th), np.sin(th)  # numpy's, on the swing's own shape (the same values broadcast)
        shape, (M, K), (r2, c2, s2) = kc.grid(r, c, s)
        out = np.empty((5 if second else 3, M, K))
        ps, pz = np.ascontiguousarray(self.points[:, 0]), np.ascontiguousarray(self.points[:, 1])
        kc.get()[0](r2, c2, s2, ps, pz, math.cos(self.direction), math.sin(self.direction), out)
        return tuple(o.reshape(shape) for o in out)

    def surface(self, x, y, *, hessian: bool = False):
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        cd, sd = math.cos(self.direction), math.sin(self.direction)
        z, dz = self.profile(x * cd + y * sd)
        out = (z, dz * cd, dz * sd)
        if not hessian:
            return out
        zero = np.zeros_like(z)
        return (*out, zero, zero, zero.copy())

    def signed_distance(self, sz: np.ndarray) -> np.ndarray:
        """Signed distance of points (..., 2) of the profile plane (s, z) to the profile (m, positive above)."""
        sz = np.asarray(sz, dtype=float)
        flat = sz.reshape(-1, 2)
        p = self.points
        a, b = p[:-1], p[1:]
        ab = b - a
        t = np.clip(np.einsum("nsk,sk->ns", flat[:, None, :] - a[None], ab) / np.sum(ab * ab, axis=1), 0.0, 1.0)
        closest = a[None] + t[..., None] * ab[None]
        dist = np.min(np.linalg.norm(flat[:, None, :] - closest, axis=2), axis=1)
        # the flat continuations beyond the ends
        dist = np.minimum(dist, np.where(flat[:, 0] < p[0, 0], np.abs(flat[:, 1] - p[0, 1]), np.inf))
        dist = np.minimum(dist, np.where(flat[:, 0] > p[-1, 0], np.abs(flat[:, 1] - p[-1, 1]), np.inf))
        sign = np.where(self.profile(flat[:, 0])[0] - flat[:, 1] > 0, -1.0, 1.0)
        return (sign * dist).reshape(sz.shape[:-1])

    def to_dict(self) -> dict:
        return {"points": self.points.tolist(), "direction": self.direction}

    def mesh(self, half_size: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
        H = float(half_size)
        ps = self.points[:, 0]
        s = np.unique(np.concatenate([[-H, H], ps[(ps > -H) & (ps < H)]]))
        n = s.size
        S, T = np.meshgrid(s, [-H, H])  # row 0 at t = -H, row 1 at t = +H (t across the profile)
        cd, sd = math.cos(self.direction), math.sin(self.direction)
        Z = np.broadcast_to(self.profile(s)[0], S.shape)
        V = np.stack([S * cd - T * sd, S * sd + T * cd, Z], axis=-1).reshape(-1, 3)
        k = np.arange(n - 1)
        faces = np.concatenate([np.stack([k, k + 1, n + k + 1], 1), np.stack([k, n + k + 1, n + k], 1)])
        return V, faces


@dataclass(frozen=True)
class TerrainGrid(TerrainSurface):
    """A height grid through the survey nodes, flat at the edge height outside.

    Attributes:
        x: (nx >= 2,) strictly increasing world x of the grid columns (m).
        y: (ny >= 2,) strictly increasing world y of the grid rows (m).
        z: (ny, nx) heights (m): ``z[i, j]`` at ``(x[j], y[i])``.
        interpolation: ``"cubic"`` (C1 bicubic Hermite, the default) or
            ``"linear"`` (bilinear), see the module.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    interpolation: str = "cubic"

    def __post_init__(self) -> None:
        if self.interpolation not in INTERPOLATIONS:
            raise SoilError(
                f"terrain interpolation = {self.interpolation!r}: expected one of {', '.join(INTERPOLATIONS)}"
            )
        axes = []
        for name in ("x", "y"):
            a = _array(getattr(self, name), f"grid {name}", 1, f"a list of at least 2 increasing {name} values (m)")
            if a.size < 2:
                raise SoilError(f"terrain grid {name}: expected at least 2 values (m), got {a.size}")
            _in_range(a, f"grid {name}", _MAX_XY, "m from the swing axis")
            _increasing(a, f"grid {name}:", "indices")
            axes.append(a)
        gx, gy = axes
        z = _array(self.z, "grid z", 2, f"{gy.size} rows (one per y) of {gx.size} heights (one per x) in m")
        if z.shape != (gy.size, gx.size):
            raise SoilError(
                f"terrain grid z: expected {gy.size} rows (one per y) of {gx.size} heights (one per x) in m, "
                f"got shape {z.shape}"
            )
        _in_range(z, "grid z", _MAX_Z, "m above the track bottom")
        object.__setattr__(self, "x", gx)
        object.__setattr__(self, "y", gy)
        object.__setattr__(self, "z", z)
        if self.interpolation == "cubic":  # node slopes (three-point, 0 across the border) and cross slopes
            object.__setattr__(self, "_nodes", cubic_nodes(gx, gy, z))

    def surface(self, x, y, *, hessian: bool = False):
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        i, t, kx = cell(self.x, x)
        j, u, ky = cell(self.y, y)
        if self.interpolation == "cubic":
            return bicubic(self.x, self.y, self._nodes, i, t, kx, j, u, ky, hessian)
        return bilinear(self.z, i, t, kx, j, u, ky, hessian)

    @classmethod
    def from_csv(cls, path: str | Path, interpolation: str = "cubic") -> TerrainGrid:
        """Read a survey CSV: header ``x,y,z`` (m), one row per grid node (see the module)."""
        path = Path(path)
        try:
            lines = path.read_text().splitlines()
        except OSError as exc:
            raise SoilError(f"{path}: cannot read the terrain file: {exc.strerror or exc}") from None
        rows = [(n, row) for n, row in enumerate(csv.reader(lines), 1) if row and not row[0].lstrip().startswith("#")]
        if not rows or [c.strip().lower() for c in rows[0][1]] != ["x", "y", "z"]:
            raise SoilError(f"{path}: expected a header line 'x,y,z' (m) before the grid nodes")
        pts = []
        for n, row in rows[1:]:
            if len(row) != 3:
                raise SoilError(f"{path}: line {n}: expected 3 values x, y, z (m), got {len(row)}")
            vals = [_number(c) for c in row]
            bad = [k for k, v in enumerate(vals) if not math.isfinite(v)]
            if bad:
                k = bad[0]
                raise SoilError(f"{path}: line {n}, column {'xyz'[k]}: {row[k].strip()!r} is not a finite number (m)")
            pts.append(vals)
        if not pts:
            raise SoilError(f"{path}: no grid nodes after the header")
        P = np.array(pts)
        gx, gy = np.unique(P[:, 0]), np.unique(P[:, 1])
        if len(P) != gx.size * gy.size:
            raise SoilError(
                f"{path}: {len(P)} nodes do not form a full grid of the {gx.size} x values and {gy.size} y "
                f"values present ({gx.size * gy.size} nodes, each (x, y) exactly once)"
            )
        z = np.full((gy.size, gx.size), np.nan)
        ix, iy = np.searchsorted(gx, P[:, 0]), np.searchsorted(gy, P[:, 1])
        z[iy, ix] = P[:, 2]
        if np.isnan(z).any():
            raise SoilError(f"{path}: some (x, y) nodes appear twice and others are missing: not a full grid")
        try:
            return cls(gx, gy, z, interpolation)
        except SoilError as exc:
            raise SoilError(f"{path}: {exc}") from None

    def to_dict(self) -> dict:
        grid = {"x": self.x.tolist(), "y": self.y.tolist(), "z": self.z.tolist()}
        return {"grid": grid, "interpolation": self.interpolation}

    def mesh(self, half_size: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
        H = float(half_size)
        xs, ys = (np.unique(np.concatenate([[-H, H], a[(a > -H) & (a < H)]])) for a in (self.x, self.y))
        sub = 1 if self.interpolation == "linear" else max(1, min(4, int(400 / max(xs.size, ys.size))))
        if sub > 1:  # cubic cells are drawn with sub x sub quads inside the grid
            xs, ys = (subdivide(a, sub, g[0], g[-1]) for a, g in ((xs, self.x), (ys, self.y)))
        nx, ny = xs.size, ys.size
        X, Y = np.meshgrid(xs, ys)
        XC, YC = np.meshgrid(0.5 * (xs[:-1] + xs[1:]), 0.5 * (ys[:-1] + ys[1:]))
        pts = np.concatenate([np.column_stack([X.ravel(), Y.ravel()]), np.column_stack([XC.ravel(), YC.ravel()])])
        V = np.column_stack([pts, self.surface(pts[:, 0], pts[:, 1])[0]])
        idx = np.arange(nx * ny).reshape(ny, nx)
        c00, c10, c11, c01 = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
        m = nx * ny + np.arange((nx - 1) * (ny - 1)).reshape(ny - 1, nx - 1)  # cell centres
        faces = np.concatenate(
            [np.stack([a, b, m], -1).reshape(-1, 3) for a, b in ((c00, c10), (c10, c11), (c11, c01), (c01, c00))]
        )
        return V, faces


def terrain_from_dict(raw, base: str | Path | None = None) -> TerrainSurface:
    """The terrain of a script's [terrain] table or a result's ``terrain`` entry.

    Args:
        raw: a dict with exactly one of ``points`` (+ optional ``direction``),
            ``grid`` or ``file`` (see the module); a bare list of points (a
            profile at direction 0); an empty dict or list: flat ground at z = 0.
        base: folder that a relative ``file`` is relative to (default: the
            current directory).

    Raises:
        SoilError: naming the key and what was expected.
    """
    if isinstance(raw, TerrainSurface):
        return raw
    if isinstance(raw, (list, tuple)):
        return Terrain(raw) if len(raw) else Terrain.flat()
    if not isinstance(raw, dict):
        raise SoilError(f"terrain: expected a table with points, grid or file, got {raw!r}")
    known = {"points", "direction", "grid", "file", "interpolation"}
    bad = sorted(set(raw) - known)
    if bad:
        raise SoilError(f"unknown keys {bad} (known: {sorted(known)})")
    given = [k for k in ("points", "grid", "file") if k in raw]
    if len(given) > 1:
        raise SoilError(f"give one of points, grid or file, got {given}")
    if "direction" in raw and "points" not in raw:
        raise SoilError("direction applies to a profile (points = [[s, z], ...]) only")
    if "interpolation" in raw and "points" in raw:
        raise SoilError("interpolation applies to a height grid (grid or file) only; a profile is linear")
    interp = raw.get("interpolation", "cubic")
    if not given:
        return Terrain.flat()
    if "points" in raw:
        return Terrain(raw["points"], raw.get("direction", 0.0))
    if "grid" in raw:
        g = raw["grid"]
        if not isinstance(g, dict) or set(g) != {"x", "y", "z"}:
            keys = sorted(g) if isinstance(g, dict) else g
            raise SoilError(f"grid: expected a table {{x = [...], y = [...], z = [[...], ...]}} (m), got {keys!r}")
        return TerrainGrid(g["x"], g["y"], g["z"], interp)
    f = raw["file"]
    if not isinstance(f, str) or not f:
        raise SoilError(f"file must be the path of a survey CSV (x,y,z in m), got {f!r}")
    path = Path(f)
    if base is not None and not path.is_absolute():
        path = Path(base) / path
    return TerrainGrid.from_csv(path, interp)


def _array(value, field: str, ndim: int, what: str) -> np.ndarray:
    """A finite float array of ``ndim`` dimensions from nested lists of numbers (no bools or strings)."""
    if isinstance(value, np.ndarray) and value.dtype.kind in "fiu":
        arr = value.astype(float)
    else:
        try:
            arr = np.array(value, dtype=float)
            elems = np.array(value, dtype=object).ravel()
        except (TypeError, ValueError):
            raise SoilError(f"terrain {field}: expected {what}, got {_short(value)}") from None
        if any(isinstance(e, bool) or not isinstance(e, (numbers.Real, np.number)) for e in elems):
            raise SoilError(f"terrain {field}: expected numbers ({what}), got {_short(value)}")
    if arr.ndim != ndim:
        raise SoilError(f"terrain {field}: expected {what}, got an array of shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise SoilError(f"terrain {field}: expected finite numbers ({what}), got {_short(value)}")
    return arr


def _increasing(a: np.ndarray, field: str, what: str) -> None:
    bad = np.flatnonzero(np.diff(a) <= 0)
    if bad.size:
        i = int(bad[0])
        raise SoilError(
            f"terrain {field} must be strictly increasing, got {a[i]:g} then {a[i + 1]:g} m at {what} {i} and {i + 1}"
        )


def _in_range(a: np.ndarray, field: str, limit: float, unit: str) -> None:
    if a.size and np.max(np.abs(a)) > limit:
        v = float(a.flat[int(np.argmax(np.abs(a)))])
        raise SoilError(
            f"terrain {field}: {v:g} is beyond +-{limit:g}: expected {unit} (SI units, in the machine's frame)"
        )


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."
