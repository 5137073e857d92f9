"""The real-time control-barrier safety filter on a learned ``h``: the assist.

For a state ``x`` and the user's command ``u_nominal`` the filter returns

    u = argmin |u - u_nominal|_W^2
        subject to  grad h(p_k) . (a_k(x) + B_k(x) u) + phi(h(p_k) - level) >= 0   for every k,
                    u_min <= u <= u_max

with ``p_k`` the model's barrier points at ``x`` (:attr:`casl.SafetyModel.body`: the rim of the
wheelchair's footprint for a ``casl.model/v2`` fit, one look-ahead point for a ``v1`` model) and
``pdot_k = a_k + B_k u`` from :meth:`casl.ControlAffine.body_rates`. For the unicycle both ``v``
and ``omega`` move every rim point, so the filter can brake *and* steer. ``W = diag(weights)``.
The kept set is ``{h >= level}`` at every barrier point, so the whole chair stays in it.
``phi(s) = alpha s`` for ``s >= 0``: in the kept set ``h`` may fall toward the level at the rate
``alpha``. At a point already below it (:class:`FilterConfig` ``below_level``, default
``"hold"``) ``h`` may not fall and may rise ("do not make it worse, let it get better"), so
standing still always meets every row and a command is projected onto what is allowed, not cut
to zero; an input that does not drive forward is bound by the rear points only, so turning in
place is never blocked; ``"climb"``, the former rule, asked ``h`` to climb back at
``recovery (level - h)``, which from a start in red no bounded input met (measured:
``docs/worlds.md``). For a margins model (``h`` read from the world's geometry, the person's
comfort as its level) a point below the level may still lose ``h`` as fast as driving on at
``creep_speed`` would, and ever slower near ``h = 0``: a door narrower than the person's margin
is passed slowly, not refused (:class:`FilterConfig`; ``docs/margins.md``). :func:`way_out`
names the move the assist lets through, in plain words.

The unicycle's top speed is at most ``sqrt(2 braking lookahead)`` (:class:`FilterConfig`): the
filter reads ``h`` no farther ahead than the look-ahead, and from faster the chair cannot stop
within it (flat out, an assisted chair ran deep into the learned unsafe set and stopped there
for good; measured: ``docs/worlds.md``).

Each row is a half-plane ``c_k . u >= d_k`` (``c_k = B_k' grad h``, ``d_k = -phi(h_k - level) -
grad h . a_k``), and the rows are solved exactly, without a solver (:mod:`casl.filter.qp`). For
the unicycle and the planar single integrator on a lattice model the whole step runs compiled
where the installation has it (:mod:`casl.filter.compiled`; :attr:`SafetyFilter.compiled`), the
same step as in Python.

The modules, each building on those before it: ``config`` (:class:`FilterConfig`, the assist's
settings), ``qp`` (the exact small-QP solvers, which know nothing of ``h``), ``problem``
(:class:`FilterProblem`, :class:`FilterResult`, :func:`solve`), ``sectors`` (the unicycle's
barrier points in use at each heading), ``points`` (the planar single integrator's step),
``compiled`` (the step in C), ``way_out`` (:func:`way_out`: the move the assist lets through, in
plain words, for a readout) and ``safety_filter``
(:class:`SafetyFilter`, which builds each step's rows and solves them).
"""

from casl.filter.compiled import BACKENDS as _BACKENDS
from casl.filter.config import FilterConfig
from casl.filter.problem import FilterProblem, FilterResult, solve
from casl.filter.safety_filter import SafetyFilter
from casl.filter.way_out import WayOut, way_out

# isort: split
# The solvers the tests read, re-exported (``X as X``) so that every import of them keeps working.
from casl.filter.qp import _best_candidate as _best_candidate
from casl.filter.qp import _solve as _solve
from casl.filter.qp import _solve2 as _solve2


def available_backends() -> tuple[str, ...]:
    """The filter steps this installation has: ``("compiled", "python")`` or ``("python",)``
    (``SafetyFilter(backend=...)``; :mod:`casl.core.backends`)."""
    return _BACKENDS


__all__ = [
    "FilterConfig",
    "FilterProblem",
    "FilterResult",
    "SafetyFilter",
    "WayOut",
    "available_backends",
    "solve",
    "way_out",
]
