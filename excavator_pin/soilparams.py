"""Soil parameters of the modified FEE: their admissible ranges, literature presets, soil files.

Units: SI throughout. The five parameters of Luengo, Singh & Cannon (1998)'s
modified Fundamental Earthmoving Equation (:mod:`excavator_pin.soil`):

* ``delta``: soil-tool friction angle (rad), 0 .. 45 deg;
* ``phi``: internal friction angle (rad), 1 .. 60 deg;
* ``beta``: failure-plane angle (rad), 5 .. 80 deg;
* ``gamma``: soil density (kg/m^3), 500 .. 3000;
* ``c``: cohesion (Pa), 0 .. 1 MPa.

A value outside its range raises :class:`~excavator_pin.terrain.SoilError`,
naming the likely unit mistake (degrees for rad, t/m^3 for kg/m^3, kPa for
Pa). :data:`PRESETS` holds typical values of the geotechnical literature
(see its comment). A soil file is a JSON object with the five parameters at
the top level in SI units, an optional ``units`` entry (which must say the
SI units) and the fields a fit adds (:class:`~excavator_pin.identify.SoilEstimate`);
:func:`load_soil` reads a preset name, such a file or parameters.

Everything here is re-exported by :mod:`excavator_pin.soil`, so
``from excavator_pin.soil import load_soil`` keeps working.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from .terrain import SoilError

__all__ = ["PRESETS", "SOIL_FILE_KEYS", "SoilParameters", "load_soil"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SoilParameters:
    """The five soil parameters of the modified FEE (SI units).

    Attributes:
        delta: soil-tool friction angle (rad), 0 .. 45 deg.
        phi: internal friction angle (rad), 0 .. 60 deg (exclusive of 0).
        beta: failure-plane angle (rad), 5 .. 80 deg.
        gamma: soil density (kg/m^3), 500 .. 3000.
        c: cohesion (Pa), 0 .. 1 MPa.
    """

    delta: float
    phi: float
    beta: float
    gamma: float
    c: float

    #: admissible bounds (lower, upper) per parameter, SI units
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {
        "delta": (0.0, math.radians(45.0)),
        "phi": (math.radians(1.0), math.radians(60.0)),
        "beta": (math.radians(5.0), math.radians(80.0)),
        "gamma": (500.0, 3000.0),
        "c": (0.0, 1.0e6),
    }

    def __post_init__(self) -> None:
        for name, (lo, hi) in self.BOUNDS.items():
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
                unit = "kg/m3" if name == "gamma" else "Pa" if name == "c" else "rad"
                hint = ""
                if unit == "rad" and isinstance(v, (int, float)) and lo <= math.radians(v) <= hi:
                    hint = f"; it looks like degrees: {v:g} deg = {math.radians(v):.4f} rad"
                elif name == "gamma" and isinstance(v, (int, float)) and lo <= v * 1e3 <= hi:
                    hint = f"; it looks like t/m3: {v:g} t/m3 = {v * 1e3:g} kg/m3"
                elif name == "c" and isinstance(v, (int, float)) and lo <= v / 1e3 <= hi:
                    hint = "; c is in Pa (1 MPa at most)"
                raise SoilError(
                    f"soil parameter {name} = {v!r} {unit} outside its admissible range [{lo:.6g}, {hi:.6g}] {unit}"
                    f"{hint}"
                )

    #: the unit of each parameter in soil files
    UNITS: ClassVar[dict[str, str]] = {"delta": "rad", "phi": "rad", "beta": "rad", "gamma": "kg/m3", "c": "Pa"}

    def as_array(self) -> np.ndarray:
        """(5,) array (delta, phi, beta, gamma, c)."""
        return np.array([self.delta, self.phi, self.beta, self.gamma, self.c])

    @classmethod
    def from_array(cls, x: np.ndarray) -> SoilParameters:
        """From a (5,) array (delta, phi, beta, gamma, c)."""
        return cls(*(float(v) for v in x))

    def to_dict(self) -> dict:
        """The soil-file dict: the five parameters at the top level, SI units."""
        return {**asdict(self), "units": dict(self.UNITS)}

    def save(self, path: str | Path, **extra) -> None:
        """Write a soil JSON file; ``extra`` keys sit beside the parameters."""
        Path(path).write_text(json.dumps({**self.to_dict(), **extra}, indent=2))


#: the keys a soil file may hold: the parameters, their units, what a fit adds (SoilEstimate) and notes
SOIL_FILE_KEYS = {
    *("delta", "phi", "beta", "gamma", "c", "units"),
    *("objective_Ns", "initial_objective_Ns", "initial", "rms_error_N", "relative_rms_error", "sensitivity_N"),
    *("correlation", "tradeoffs", "fitted_intervals", "starts", "seed", "success", "notes"),
    *("comment", "description", "source", "name"),
}


def _deg(x: float) -> float:
    return math.radians(x)


#: Presets: typical values of the literature. Densities, friction angles and
#: cohesions from standard geotechnical tables (Das, Principles of Geotechnical
#: Engineering; Holtz & Kovacs; McKyes, Soil Cutting and Tillage, 1985) and the
#: ranges of Luengo, Singh & Cannon (1998). Soil-tool friction delta is taken
#: as about 2/3 phi (a common steel-soil assumption) and the failure-plane angle
#: beta as 45 deg - phi/2 (Rankine passive failure).
PRESETS: dict[str, SoilParameters] = {
    "dry_sand": SoilParameters(_deg(25.0), _deg(37.0), _deg(26.5), 1600.0, 0.0),
    "moist_sand": SoilParameters(_deg(23.0), _deg(34.0), _deg(28.0), 1800.0, 2.0e3),
    "loam": SoilParameters(_deg(19.0), _deg(29.0), _deg(30.5), 1850.0, 12.0e3),
    "clay": SoilParameters(_deg(13.0), _deg(20.0), _deg(35.0), 1950.0, 50.0e3),
    "gravel": SoilParameters(_deg(27.0), _deg(40.0), _deg(25.0), 2000.0, 0.0),
}


def load_soil(spec: str | Path | SoilParameters) -> SoilParameters:
    """A soil from a preset name, a soil JSON file, or parameters.

    Args:
        spec: a key of :data:`PRESETS` (e.g. ``"loam"``), the path of a JSON
            file with ``delta, phi, beta, gamma, c`` at the top level (SI), or a
            :class:`SoilParameters`.

    Raises:
        SoilError: unknown preset, unreadable file, missing or bad field.
    """
    if isinstance(spec, SoilParameters):
        return spec
    key = str(spec)
    if key in PRESETS:
        return PRESETS[key]
    path = Path(key)
    if path.is_dir():
        raise SoilError(f"soil {key!r}: is a folder, expected a preset ({', '.join(PRESETS)}) or a soil JSON file")
    if not path.is_file():
        import difflib

        close = difflib.get_close_matches(key.lower(), list(PRESETS), n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise SoilError(f"soil {key!r}: neither a preset ({', '.join(PRESETS)}) nor an existing file{hint}")
    try:
        raw = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise SoilError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(raw, dict):
        raise SoilError(f"{path}: expected a JSON object with delta, phi, beta, gamma, c")
    units = raw.get("units")
    if units is not None:
        want = SoilParameters.UNITS
        bad = {k: v for k, v in units.items() if k in want and v != want[k]} if isinstance(units, dict) else units
        if bad or not isinstance(units, dict):
            raise SoilError(
                f"{path}: field 'units': {bad!r}: the soil file is in SI units "
                f"({', '.join(f'{k} {v}' for k, v in want.items())}); convert the values and the 'units' entry"
            )
    unknown = sorted(set(raw) - SOIL_FILE_KEYS)
    if unknown:
        log.warning(
            "%s: unknown keys %s ignored (a soil file has %s at the top level, SI units)",
            path,
            unknown,
            ", ".join(SoilParameters.BOUNDS),
        )
    vals = []
    for name in ("delta", "phi", "beta", "gamma", "c"):
        if name not in raw:
            raise SoilError(f"{path}: field {name!r} missing (SI units: rad, rad, rad, kg/m3, Pa)")
        v = raw[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise SoilError(f"{path}: field {name!r} must be a number, got {v!r}")
        vals.append(float(v))
    try:
        return SoilParameters(*vals)
    except SoilError as exc:
        raise SoilError(f"{path}: {exc}") from None
