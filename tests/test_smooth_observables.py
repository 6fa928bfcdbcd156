"""The differentiable thrombus measures equal the reported ones on the paper's vessel.

Under the hard rules (activation 0 or 1) ``robust_height``, ``thickness`` and ``count``
are the same arithmetic on the same members as ``observables.thrombus``, so they agree to
round-off (1e-12 relative); ``height`` is a soft maximum, above the hard one by at most
tau ln N for N members.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sphjax
from sphjax.analysis import observables


def _with_thrombus(sim, height: float):
    """The initial state with every fluid particle over the injury below ``height`` made a
    platelet of the thrombus: activated, linked since t = -1 s."""
    state = sim.initial_state()
    lay = sim.layout
    x = np.asarray(state.x)
    x0, x1 = lay.injury
    chosen = (
        (np.asarray(state.kind) == sphjax.state.FLUID)
        & (x[:, 0] >= x0)
        & (x[:, 0] <= x1)
        & (x[:, 1] - lay.y_lo < height)
    )
    mask = jnp.asarray(chosen)
    return state._replace(
        platelet=state.platelet | mask,
        activation=jnp.where(mask, 1.0, state.activation),
        hops=jnp.where(mask, 1, state.hops),
        linked_since=jnp.where(mask, -1.0, state.linked_since),
    ), int(chosen.sum())


@pytest.mark.parametrize("dx", [2e-6, 1e-6])
def test_smooth_measures_equal_the_hard_ones(dx):
    sim = sphjax.build(sphjax.scenes.vessel(dx=dx, dt=None))
    params, lay, tau = sim.params(), sim.layout, 0.25 * dx
    empty = observables.differentiable(sim.initial_state(), lay, params, tau=tau)
    assert all(float(v) == 0.0 for v in empty.values())  # no thrombus, no height
    state, n = _with_thrombus(sim, 9e-6)
    hard = observables.thrombus(state, lay, params)
    smooth = observables.differentiable(state, lay, params, tau=tau)
    assert hard["thrombus"] == n > 10
    assert float(smooth["count"]) == n
    for name in ("robust_height", "thickness"):
        assert float(smooth[name]) == pytest.approx(hard[name], rel=1e-12), name
    assert hard["height"] <= float(smooth["height"]) <= hard["height"] + tau * math.log(n)
    # the gradient reaches the members' positions, and only theirs
    g = jax.grad(
        lambda x: observables.differentiable(state._replace(x=x), lay, params)["robust_height"]
    )(state.x)
    assert np.all(np.isfinite(np.asarray(g))) and float(jnp.sum(jnp.abs(g))) > 0
    outside = ~np.asarray(observables.in_thrombus(state, 3e-3))
    assert float(jnp.max(jnp.abs(g[outside]))) == 0.0


def test_the_run_observable_is_the_reported_one():
    # the paper's vessel at dx = 2 um with the paper's random start, so that platelets on
    # the injury adhere within the run, and persist = 0 so that they count at once
    scene = sphjax.scenes.vessel(re=0.03, dx=2e-6, dt=None, paper_rules=True)
    scene = scene.replace(platelets=dataclasses.replace(scene.platelets, persist=0.0))
    sim = sphjax.build(scene)
    params, n = sim.params(), 60
    times = [n * scene.dt]
    state = sim.advance(sim.init(params), params, n).state
    hard = observables.thrombus(state, sim.layout, params, persist=0.0)
    assert hard["thrombus"] > 0
    for name in ("robust_height", "thickness"):
        f = jax.jit(observables.observable_fn(sim, times, name, extra=8))
        value = float(f(params)[0])
        assert value == pytest.approx(hard[name], rel=1e-9, abs=1e-15), name
    bad = jax.jit(observables.observable_fn(sim, times, "thickness", extra=8))
    assert math.isnan(float(bad(params._replace(K_ad=jnp.asarray(jnp.nan)))[0]))
