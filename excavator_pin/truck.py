"""The truck as an obstacle for the bucket: a box the bucket must pass above.

Units: m, rad. Horizontal positions are polar about the swing axis: a point at
radius r in the arm plane at swing angle theta. The truck's box is centred at
``distance`` from the swing axis in the direction ``swing``; its ``box_width``
runs radially and its ``box_length`` tangentially. The machine stands on the
ground at z = 0, so heights are above the track bottom::

        top view                      side view (along the radius)
     ^ tangential (v)
     |   +---------+                   bucket   o   z >= box_height + clearance
     |   |  box    | box_length                     over the box
     |   +---------+                   +-----------+ box_height
     +---------------> radial (u)      |   truck   |
       box_width around distance       +-----------+ 0

The requirement is smooth. ``I(p)`` is a product of C2 smoothsteps of the
horizontal offsets ``|u|`` and ``|v|``: 1 over the box, 0 farther than ``band``
outside it. The truck clearance is then::

    c(p) = I (z - box_height - clearance) + (1 - I) * 1 m   >= 0

It equals the height above the required level over the box, it is 1 m (never
active) away from it, and it blends in the band, which makes it a conservative
safety margin. The box is treated as solid: the bucket does not enter it.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields

import numpy as np

from .errors import ExcavatorPinError

__all__ = ["Truck", "truck_clearance"]

#: value of the clearance (m) away from the truck
_AWAY = 1.0


@dataclass(frozen=True)
class Truck:
    """The truck's box (SI units).

    Attributes:
        swing: direction of the box centre from the swing axis (rad).
        distance: swing axis to box centre (m).
        box_height: top of the side boards above the ground (m).
        box_length: tangential extent of the box (m).
        box_width: radial extent of the box (m).
        clearance: how far the bucket outline must stay above the box (m).
        band: width of the smooth transition around the box footprint (m).
    """

    swing: float = math.pi / 2
    distance: float = 6.0
    box_height: float = 2.9
    box_length: float = 5.5
    box_width: float = 2.5
    clearance: float = 0.1
    band: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise ExcavatorPinError(f"truck {f.name} = {v!r}: expected a finite number")
            object.__setattr__(self, f.name, float(v))
        for name in ("distance", "box_height", "box_length", "box_width", "band"):
            if getattr(self, name) <= 0:
                raise ExcavatorPinError(f"truck {name} = {getattr(self, name)!r}: expected > 0 m")
        if self.clearance < 0:
            raise ExcavatorPinError(f"truck clearance = {self.clearance!r}: expected >= 0 m")
        if self.distance <= 0.5 * self.box_width:
            raise ExcavatorPinError(
                f"truck distance = {self.distance!r} m: the box ({self.box_width!r} m wide) would cover the swing axis"
            )

    @classmethod
    def from_dict(cls, table: dict) -> Truck:
        """A truck from a script's ``[truck]`` table (unknown keys are an error)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise ExcavatorPinError(f"truck: unknown keys {unknown} (known: {sorted(known)})")
        bad = [k for k, v in table.items() if isinstance(v, bool) or not isinstance(v, numbers.Real)]
        if bad:
            raise ExcavatorPinError(f"truck: {bad} must be numbers, got {[table[k] for k in bad]!r}")
        return cls(**{k: float(v) for k, v in table.items()})


def _smoothstep(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """C2 step 0 -> 1 on [0, 1] and its derivative."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x**2), 30.0 * x**2 * (1.0 - x) ** 2


def truck_clearance(
    truck: Truck, r: np.ndarray, z: np.ndarray, theta: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Truck clearance of points and its derivatives (see the module).

    Args:
        truck: the truck.
        r: radius of each point in the arm plane (m), any shape.
        z: height above the ground (m), same shape.
        theta: swing angle (rad), broadcastable to that shape.

    Returns:
        ``(c, dc/dr, dc/dz, dc/dtheta)``, each of the points' shape (m, -, -, m/rad).
    """
    phi = theta - truck.swing
    cp, sp = np.cos(phi), np.sin(phi)
    u, v = r * cp - truck.distance, r * sp
    w = truck.band
    Sa, dSa = _smoothstep((0.5 * truck.box_width + w - np.abs(u)) / w)
    Sb, dSb = _smoothstep((0.5 * truck.box_length + w - np.abs(v)) / w)
    I = Sa * Sb
    dI_du = -dSa * np.sign(u) / w * Sb
    dI_dv = -Sa * dSb * np.sign(v) / w
    H = truck.box_height + truck.clearance
    c = I * (z - H) + (1.0 - I) * _AWAY
    dc_dI = z - H - _AWAY
    dc_dr = dc_dI * (dI_du * cp + dI_dv * sp)
    dc_dtheta = dc_dI * (dI_du * (-r * sp) + dI_dv * (r * cp))
    return c, dc_dr, I, dc_dtheta
