"""Pair lists: exactly the brute-force pair set, and no pair dropped on overflow."""

import dataclasses

import jax.numpy as jnp
import numpy as np

from sphjax import build, scenes
from sphjax.neighbors import Pairs, pair_arrays, wrap


def brute_pairs(x, extent, periodic, cutoff, exclude):
    dr = x[:, None] - x[None]
    dr = np.where(periodic, dr - extent * np.round(dr / extent), dr)
    close = np.sum(dr**2, -1) < cutoff**2
    i, j = np.nonzero(np.triu(close, 1) & ~(exclude[:, None] & exclude[None]))
    return set(zip(i.tolist(), j.tolist(), strict=True))


def listed_pairs(pairs: Pairs, x, period, periodic, cutoff):
    i, j = np.asarray(pairs.i), np.asarray(pairs.j)
    n = len(x)
    keep = i < n
    i, j = i[keep], j[keep]
    dr = np.asarray(wrap(jnp.asarray(x[i] - x[j]), jnp.asarray(period), periodic))
    close = np.sum(dr**2, -1) < cutoff**2
    return {(min(a, b), max(a, b)) for a, b in zip(i[close], j[close], strict=True)}


def test_pairs_match_brute_force_in_a_periodic_channel():
    scene = scenes.poiseuille(10)
    sim = build(scene)
    lay = sim.layout
    rng = np.random.default_rng(0)
    x = lay.x + rng.uniform(-0.2, 0.2, lay.x.shape) * scene.numerics.dx * (lay.kind == 0)[:, None]
    x[:, 0] %= lay.extent[0]
    pairs = sim.parts.pair_fns.allocate(jnp.asarray(x))
    exclude = lay.kind == 1
    periodic = scene.geometry.periodic
    want = brute_pairs(x, lay.extent, np.asarray(periodic), scene.cutoff, exclude)
    got = listed_pairs(pairs, x, lay.extent, periodic, scene.cutoff)
    assert got == want
    assert not bool(pairs.overflow)


def test_overflow_is_detected_and_the_chunk_rerun():
    scene = scenes.poiseuille(10)
    sim = build(scene)
    params = sim.params()
    reference = sim.advance(sim.init(params), params, 50)
    carry = sim.init(params)
    small = carry.pairs._replace(i=carry.pairs.i[:100], j=carry.pairs.j[:100])
    # the too-small list overflows at its first rebuild; force one by moving the reference
    nbrs = dataclasses.replace(small.nbrs, reference_position=small.nbrs.reference_position + 1.0)
    carry = carry._replace(pairs=small._replace(nbrs=nbrs))
    out = sim.advance(carry, params, 50)
    assert out.pairs.i.shape[0] > 100
    assert not bool(out.pairs.overflow)
    np.testing.assert_allclose(np.asarray(out.state.v), np.asarray(reference.state.v), atol=1e-15)


def test_a_split_list_holds_the_same_pairs_and_rebuilds_when_a_particle_leaves_the_fluid():
    """The vessel's list splits off pairs of two fluid particles; together the two lists are
    the brute-force pair set, and an inner particle that turns into a boundary particle
    (a fluid particle that enters the outlet buffer) forces a rebuild."""
    scene = scenes.vessel(re=0.02, dx=2e-6, dt=None)
    sim = build(scene)
    params = sim.params()
    carry = sim.advance(sim.init(params), params, 20)
    state, pairs = carry.state, carry.pairs
    x, kind = np.asarray(state.x), np.asarray(state.kind)
    assert pairs.i_in is not None and pairs.i_in.shape[0] > pairs.i.shape[0]
    exclude = kind == 1
    want = brute_pairs(x, sim.layout.extent, np.zeros(2, bool), scene.cutoff, exclude)
    both = pairs._replace(i=pair_arrays(pairs)[0], j=pair_arrays(pairs)[1])
    got = listed_pairs(both, x, sim.layout.extent, (False, False), scene.cutoff)
    assert got == want
    n = len(x)
    i_in, j_in = np.asarray(pairs.i_in), np.asarray(pairs.j_in)
    live = i_in < n
    assert np.all(kind[i_in[live]] == 0) and np.all(kind[j_in[live]] == 0)
    fns, inner = sim.parts.pair_fns, sim.parts.inner(state)
    assert not bool(fns.needs_rebuild(state.x, pairs, inner))
    leaving = int(i_in[0])
    assert bool(fns.needs_rebuild(state.x, pairs, inner.at[leaving].set(False)))
    rebuilt = fns.rebuild(state.x, pairs, inner.at[leaving].set(False))
    assert leaving not in set(np.asarray(rebuilt.i_in).tolist())


def test_the_split_pass_gives_the_rates_of_one_list():
    """Inner pairs skip the wall and boundary terms: the rates of the split lists equal those
    of all pairs in one list to round-off, and so do the boundary sums where they are used
    (the particles that are not fluid)."""
    scene = scenes.vessel(re=0.02, dx=2e-6, dt=None)
    sim = build(scene)
    params = sim.params()
    carry = sim.advance(sim.init(params), params, 20)
    i, j = pair_arrays(carry.pairs)
    one = carry.pairs._replace(i=i, j=j, i_in=None, j_in=None, inner=None)
    split = sim.parts.fluid_pass(carry.state, carry.pairs, params)
    whole = sim.parts.fluid_pass(carry.state, one, params)
    boundary = np.asarray(carry.state.kind) != 0
    for name in ("acc", "drho", "bsum", "moment", "v", "rho"):
        a, b = np.asarray(getattr(split, name)), np.asarray(getattr(whole, name))
        if name == "bsum":
            a, b = a[boundary], b[boundary]
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.max(np.abs(b)), err_msg=name)
