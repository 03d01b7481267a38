"""Compiled kernels of the closed-chain layer (numba, cached on disk).

The closed-chain inverse dynamics spends almost all of its time outside
Pinocchio: the closed-form loop closure, the planar kinematics and Jacobians,
the closure series (Taylor series of the loop closure along each stroke) and
the products with ``Phi`` that project the tree's dynamics and its derivatives.
Done with numpy on small arrays, these are some 1,800 small calls per state.
This package does them in compiled loops, one pass per sample, with the same
formulas (and in the same order of operations where it matters) as the numpy
reference in :mod:`excavator_pin.planar`, :func:`excavator_pin.model.planar_configuration`
and :mod:`excavator_pin.dynamics`; ``tests/test_kernels.py`` checks them
against it. The tree's value-only inverse dynamics is :mod:`.rnea` (all samples in one
call, checked against ``pinocchio.rnea`` in ``tests/test_kernels_rnea.py``); Pinocchio keeps
``computeRNEADerivatives``.

Modules, in the order the data goes through them:

* :mod:`.jit`: the numba decorators and the one cache key of all kernel files;
* :mod:`.buffers`: the two flat buffers the kernels write (fields and offsets);
* :mod:`.packing`: the constants (mechanism, closed form, loads, hydraulics) packed;
* :mod:`.closed_form`: the closed-form loop closure;
* :mod:`.planar`: planar kinematics and its Taylor series ("jets");
* :mod:`.state`: the first kernel (checks, closed form, state, closure series);
* :mod:`.assemble`: the last kernel (projection, hydraulic view, derivatives);
* :mod:`.rnea`: the tree's inverse dynamics without derivatives (compiled on its first use);
* this module: compiling them, once per process.

It is the ground floor of the package: it imports nothing else from it, and
the modules above import it only when a kernel is first needed, so that
``import excavator_pin`` does not import numba. The kernels are compiled, or
loaded from numba's on-disk cache, the first time they are needed in a process
(or when :func:`warm_up` is called), for exactly one signature each; a call
with other types raises instead of compiling. A cold compile takes some
seconds and is announced by a log warning; later processes load the cached
machine code in a fraction of a second. The cache is next to these files when
that is writable, else in numba's user cache directory (``NUMBA_CACHE_DIR``
overrides both). An edit of any kernel file recompiles them all (:mod:`.jit`).

Conventions of the arrays (N samples, float64, C-contiguous): configurations
``Q`` (N, nv); actuated states (N, na); the planar mechanism as the arrays of
:class:`excavator_pin.planar.PlanarMechanism` (see
:func:`pack_mechanism`).
Units as in the calling modules (m, rad, N, s).
"""

from __future__ import annotations

import logging
import threading
import time
from types import SimpleNamespace

import numba

from .assemble import _assemble
from .buffers import layout
from .closed_form import _closed_form_kernel
from .jit import compiled
from .packing import pack_closed_form, pack_constants, pack_mechanism, scratch_sizes
from .state import _front

log = logging.getLogger(__name__)

__all__ = ["get", "layout", "pack_closed_form", "pack_constants", "pack_mechanism", "scratch_sizes", "warm_up"]

#: Seconds a cold compile takes on the 2-core development machine (20 s idle, 35 s busy), for the log message.
COLD_COMPILE_SECONDS = 30


@compiled
def _probe(x):
    """A trivial kernel compiled first: its cache miss tells that the cache is cold."""
    return x + 1.0


# --------------------------------------------------------------------------------------
# Compilation (lazy, announced)
# --------------------------------------------------------------------------------------

_lock = threading.Lock()
_compiled: SimpleNamespace | None = None


def _signatures() -> dict:
    nt = numba.types
    f1, f2, f3 = nt.float64[::1], nt.float64[:, ::1], nt.float64[:, :, ::1]
    i1, i2, i8, b1 = nt.int64[::1], nt.int64[:, ::1], nt.int64, nt.boolean
    a2, a3 = nt.float64[:, :], nt.float64[:, :, :]  # any layout: Pinocchio's own arrays for one sample
    return {
        "closed_form": i8(f2, f1, i2, f2, f1, i1),
        "front": i8(f3, f1, f2, f2, f1, i2, f1, f1, i1, i8, b1, b1, f1, i1),
        "assemble": nt.void(f3, f2, a2, a3, a3, a3, f1, i2, f1, f3, f1, f1, i1, b1, b1, b1, f1, i1),
    }


_KERNELS = {"closed_form": _closed_form_kernel, "front": _front, "assemble": _assemble}


def _compile() -> SimpleNamespace:
    t0 = time.perf_counter()
    _probe.compile((numba.types.float64,))
    cold = sum(_probe.stats.cache_misses.values()) > 0
    if cold:
        log.warning(
            "compiling the closed-chain kernels with numba (about %d s, once; later runs load them from the cache)",
            COLD_COMPILE_SECONDS,
        )
    sigs = _signatures()
    for name, disp in _KERNELS.items():
        disp.compile(sigs[name])
        disp.disable_compile()  # exactly these signatures: another type is an error, never a silent compile
    dt = time.perf_counter() - t0
    hits = sum(sum(d.stats.cache_hits.values()) for d in _KERNELS.values())
    cache_dir = _front.stats.cache_path
    log.info("closed-chain kernels ready in %.2f s (%d of %d loaded from %s)", dt, hits, len(_KERNELS), cache_dir)
    return SimpleNamespace(seconds=dt, cold=cold, cache_dir=cache_dir, **_KERNELS)


def get() -> SimpleNamespace:
    """The compiled kernels, compiled or loaded from the cache on first use (thread-safe).

    Attributes ``closed_form``, ``front``, ``assemble`` (the dispatchers),
    ``seconds`` (what preparing them took in this process), ``cold`` (True if
    they were compiled, not loaded) and ``cache_dir``.
    """
    global _compiled
    if _compiled is None:
        with _lock:
            if _compiled is None:
                _compiled = _compile()
    return _compiled


def warm_up() -> float:
    """Compile (or load from the cache) every kernel now; returns the seconds it took in this process.

    Call it at a moment of your choosing (after installing, before a timed run);
    otherwise the first closed-chain call does it.
    """
    return get().seconds
