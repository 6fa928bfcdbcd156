"""Where a step's pair computations run: in XLA (with jax-md's lists) or in compiled loops.

A ``PairBackend`` is chosen once per scene (``choose``) and handed to the three places
that compute over pairs: the pair lists (``neighbors.pair_list``), the fluid pass
(``fluid.pair_pass``) and the platelet springs (``platelets.platelet_fns``). The XLA forms
are the reference. Each place builds its XLA form and asks the backend for what runs: the
XLA backend returns it as it is, the compiled one (``sphjax.numerics.native``) a loop that computes
the same to round-off and takes that form's derivatives (in reverse mode from a compiled
adjoint). A scene's geometry, its compiled program's shapes and its results do not depend
on the backend beyond round-off.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from sphjax.numerics import native
from sphjax.scene import Scene, SceneError


class PairBackend(NamedTuple):
    """The pair computations of one backend, each a function of the XLA form it replaces."""

    name: str  # "native" or "xla" (``Numerics.pair_backend``)
    # ``(radius, periodic, period) -> find`` (``native.find_pairs``), or None: jax-md's lists
    find_pairs: Callable | None
    rates: Callable  # ``(settings, xla_rates) -> rates``: the fluid pass's sums
    springs: Callable  # ``(periodic, period, xla_springs) -> springs``: the platelet springs


def _as_is(*args):
    """The XLA form (the last argument) itself."""
    return args[-1]


def _compiled_rates(settings: dict, xla_rates: Callable) -> Callable:
    """The fluid pass's sums in the compiled loop (``native.pair_rates``)."""
    return native.pair_rates(**settings, xla_rates=xla_rates)


XLA = PairBackend("xla", None, _as_is, _as_is)
NATIVE = PairBackend("native", native.find_pairs, _compiled_rates, native.springs)


def choose(scene: Scene) -> PairBackend:
    """The scene's backend: the compiled loops for float64 in 2D on a CPU where they
    compile, else XLA; ``pair_backend = "native"`` insists, ``"xla"`` declines."""
    num = scene.numerics
    if num.pair_backend == "xla":
        return XLA
    fits = num.dtype == "float64" and scene.dim == 2
    if num.pair_backend == "native" and not (fits and native.available()):
        raise SceneError(
            "pair_backend='native' needs float64 in 2D on a CPU with a C++ compiler "
            "(see the warning above, if any); use pair_backend='auto' or 'xla'"
        )
    return NATIVE if fits and native.available() else XLA
