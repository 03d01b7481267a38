"""The interface between the trajectory optimiser and a machine (a *planning client*).

The optimiser (:mod:`excavator_pin.planner`) knows nothing about excavators. A
client evaluates, on a grid of M samples of the actuated trajectory, the
efforts with their derivatives and a list of constraints, each as a *ratio*
that must stay <= 1 (value / limit). The excavator phases
(:mod:`excavator_pin.constraints`) and open-chain Pinocchio arms
(:mod:`excavator_pin.arm`) are two clients.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

__all__ = ["Between", "Constraint", "Evaluation", "PlanningClient"]


@dataclass
class Constraint:
    """Constraint ratios that must be <= 1, with partial derivatives.

    For a *sample* constraint ``ratio`` is (M, k): k ratios at each sample, and
    the partials ``d_q, d_v, d_a, d_tau`` are (M, k, na), each depending on that
    sample only. For a *global* constraint ``ratio`` is (k,) and ``d_Q`` (k, M,
    na) is its derivative with respect to the positions of all samples.

    Attributes:
        name: e.g. ``"pressure"``, ``"flow"``, ``"power"``, ``"soil_volume"``.
        ratio: value / limit (dimensionless).
        d_q, d_v, d_a, d_tau: partial derivatives (sample constraints).
        d_Q: derivative with respect to all positions (global constraints).
        labels: optional (k,) names of the k components (for messages).
        unit: optional physical unit of the constraint (e.g. ``"m"`` for a
            clearance); "" = the ratio is the only measure.
        scale: with ``unit``, the size of one ratio step in that unit, a number
            or (k,) per component: ``(ratio - 1) * scale`` is how far past its
            limit a component is (> 0 = violated), ``(1 - ratio) * scale`` its
            margin. E.g. a clearance written as ``1 - (c - c_min) / 1 m`` has
            ``unit="m"``, ``scale=1.0``. Used for messages only.
    """

    name: str
    ratio: np.ndarray
    d_q: np.ndarray | None = None
    d_v: np.ndarray | None = None
    d_a: np.ndarray | None = None
    d_tau: np.ndarray | None = None
    d_Q: np.ndarray | None = None
    labels: list[str] = field(default_factory=list)
    unit: str = ""
    scale: float | np.ndarray = 1.0

    @property
    def is_global(self) -> bool:
        return self.ratio.ndim == 1

    def excess(self, ratio: float, component: int) -> float | None:
        """How far past its limit a ratio of component ``component`` is, in :attr:`unit` (None without a unit)."""
        if not self.unit:
            return None
        scale = np.asarray(self.scale, dtype=float)
        step = float(scale) if scale.ndim == 0 else float(scale.reshape(-1)[component])
        return (float(ratio) - 1.0) * step


@dataclass
class Between:
    """Positional constraint ratios at P times between the samples, from quantities interpolated in time.

    Written by an evaluation's :attr:`Evaluation.between` hook: each of the k
    components depends on F geometric features (e.g. an outline point's two
    coordinates in the arm plane and the swing angle), known at the M samples;
    at each point p the client interpolates them from the samples,
    ``f_p = sum_m W[p, m] f_m``, and evaluates the component there exactly. The
    derivatives are then exact for that interpolant: d ratio[p, j] / d q_m =
    ``W[p, m] * d_point[p, j] @ d_feature[m, j]``.

    Attributes:
        name: the sample constraint it stands for between the samples (e.g. ``"truck"``).
        ratio: (P, k) value / limit.
        d_point: (P, k, F) derivative of each ratio with respect to its interpolated features;
            None for values only.
        d_feature: (M, k, F, na) derivative of the features at each sample with respect to that
            sample's positions; None for values only.
        labels: optional (k,) component names.
        sharp: optional (P, k) mask of the rows at a sharp feature of the constraint (e.g. an outline
            point in the truck's blending band), which the samples' rows cannot stand for; the optimiser
            may leave the other rows out of a run until one of them breaks its limit. None = all.
    """

    name: str
    ratio: np.ndarray
    d_point: np.ndarray | None = None
    d_feature: np.ndarray | None = None
    labels: list[str] = field(default_factory=list)
    sharp: np.ndarray | None = None


@dataclass
class Evaluation:
    """What a client returns for one trajectory on the sample grid.

    Attributes:
        tau: (M, na) efforts.
        dtau_dq, dtau_dv, dtau_da: (M, na, na) local derivatives.
        dtau_dQ: optional (M, na, M, na) coupling of each sample's effort to the
            positions of other samples (e.g. through the swept soil volume).
        constraints: the constraint list.
        extra: client-specific sampled quantities (pressures, flows, ...).
        between: optional hook ``between(W, derivatives) -> list[Between]``: positional
            constraints at P points between the samples, from features interpolated with the
            (P, M) matrix ``W`` (see :class:`Between`); ``derivatives`` only if the evaluation
            has them. The optimiser may impose these rows too (:mod:`excavator_pin.offgrid`);
            the dense re-check never reads them.
    """

    tau: np.ndarray
    dtau_dq: np.ndarray | None
    dtau_dv: np.ndarray | None
    dtau_da: np.ndarray | None
    dtau_dQ: np.ndarray | None
    constraints: list[Constraint]
    extra: dict = field(default_factory=dict)
    between: Callable[[np.ndarray, bool], list[Between]] | None = None


class PlanningClient(Protocol):
    """A machine the optimiser can plan for.

    Attributes:
        na: number of actuated coordinates.
        tau_max: (na,) effort capacities used to normalise the objective.
        q_lower, q_upper: (na,) position bounds (the optimiser keeps every
            control point inside them, hence every sample by the convex-hull
            property of B-splines).
    """

    na: int
    tau_max: np.ndarray
    q_lower: np.ndarray
    q_upper: np.ndarray

    def evaluate(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, derivatives: bool) -> Evaluation:
        """Efforts and constraints on (M, na) samples of position, velocity, acceleration."""
        ...


class _LazyExtra(dict):
    """An evaluation's ``extra``: a dict whose deferred entries are computed on first access.

    :meth:`defer` registers keys whose values one function computes (all of them at once). Reading
    any of them (``[]``, ``get``, ``in``, iteration, ``items``, ...) computes and stores them; until
    then they cost nothing. It pickles and copies as a plain dict of all its entries.
    """

    __slots__ = ("_deferred",)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._deferred = None

    def defer(self, keys: tuple[str, ...], compute) -> None:
        """Entries ``keys`` given by ``compute()`` (a dict with those keys) when first read."""
        self._deferred = (tuple(keys), compute)

    def _force(self) -> None:
        if self._deferred is not None:
            keys, compute = self._deferred
            self._deferred = None
            values = compute()
            for k in keys:
                if not dict.__contains__(self, k):
                    dict.__setitem__(self, k, values[k])

    def __missing__(self, key):
        if self._deferred is not None and key in self._deferred[0]:
            self._force()
            return dict.__getitem__(self, key)
        raise KeyError(key)

    def __contains__(self, key) -> bool:
        return dict.__contains__(self, key) or (self._deferred is not None and key in self._deferred[0])

    def get(self, key, default=None):
        return self[key] if key in self else default

    def __iter__(self):
        self._force()
        return dict.__iter__(self)

    def __len__(self) -> int:
        self._force()
        return dict.__len__(self)

    def keys(self):
        self._force()
        return dict.keys(self)

    def values(self):
        self._force()
        return dict.values(self)

    def items(self):
        self._force()
        return dict.items(self)

    def copy(self) -> dict:
        self._force()
        return dict(dict.items(self))

    def pop(self, key, *default):
        self._force()
        return dict.pop(self, key, *default)

    def setdefault(self, key, default=None):
        self._force()
        return dict.setdefault(self, key, default)

    def __eq__(self, other) -> bool:
        self._force()
        return dict.__eq__(self, other)

    __hash__ = None

    def __repr__(self) -> str:
        self._force()
        return dict.__repr__(self)

    def __reduce__(self):
        return (dict, (self.copy(),))
