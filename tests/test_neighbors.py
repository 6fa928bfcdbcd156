"""Pair lists: exactly the brute-force pair set, and no pair dropped on overflow."""

import dataclasses

import jax.numpy as jnp
import numpy as np

from sphjax import build, scenes
from sphjax.numerics.neighbors import OUTER, Pairs, pair_arrays, wrap
from sphjax.state import FLUID, RESERVE, WALL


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


def moved_away(pairs):
    """The lists with their reference positions (ours and jax-md's, if any) 1 m away: the
    next update rebuilds them."""
    nbrs = getattr(pairs, "nbrs", None)
    if nbrs is not None:
        nbrs = dataclasses.replace(nbrs, reference_position=nbrs.reference_position + 1.0)
        pairs = pairs._replace(nbrs=nbrs)
    return pairs._replace(reference=pairs.reference + 1.0)


def test_overflow_is_detected_and_the_chunk_rerun():
    scene = scenes.poiseuille(10)
    sim = build(scene)
    params = sim.params()
    reference = sim.advance(sim.init(params), params, 50)
    carry = sim.init(params)
    small = carry.pairs._replace(i=carry.pairs.i[:100], j=carry.pairs.j[:100])
    # the too-small list overflows at its first rebuild; force one by moving the reference
    carry = carry._replace(pairs=moved_away(small))
    out = sim.advance(carry, params, 50)
    assert out.pairs.i.shape[0] > 100
    assert not bool(out.pairs.overflow)
    np.testing.assert_allclose(np.asarray(out.state.v), np.asarray(reference.state.v), atol=1e-15)


def test_an_overflowing_platelet_list_is_grown_alone():
    scene = scenes.vessel(re=0.02, dx=2e-6, dt=None)
    sim = build(scene)
    params = sim.params()
    reference = sim.advance(sim.init(params), params, 30)
    carry = sim.init(params)
    pp = carry.platelet_pairs
    small = pp._replace(i=pp.i[:10], j=pp.j[:10])
    carry = carry._replace(platelet_pairs=moved_away(small))
    out = sim.advance(carry, params, 30)
    assert out.platelet_pairs.i.shape[0] > 10 and not bool(out.platelet_pairs.overflow)
    assert out.pairs.i.shape == carry.pairs.i.shape  # the fluid list was left as it was
    np.testing.assert_allclose(np.asarray(out.state.v), np.asarray(reference.state.v), atol=1e-15)


def test_a_split_list_holds_the_same_pairs_and_rebuilds_when_a_particle_changes_role():
    """The vessel's list splits off pairs of two fluid particles and leaves out the parked
    particles; together the two lists are the brute-force pair set without the parked
    particles, and an inner particle that turns into a boundary particle (a fluid particle
    that enters the outlet buffer) forces a rebuild."""
    scene = scenes.vessel(re=0.02, dx=2e-6, dt=None)
    sim = build(scene)
    params = sim.params()
    carry = sim.advance(sim.init(params), params, 20)
    state, pairs = carry.state, carry.pairs
    x, kind = np.asarray(state.x), np.asarray(state.kind)
    assert pairs.i_in is not None and pairs.i_in.shape[0] > pairs.i.shape[0]
    want = brute_pairs(x, sim.layout.extent, np.zeros(2, bool), scene.cutoff, kind == WALL)
    want = {(a, b) for a, b in want if RESERVE not in (kind[a], kind[b])}
    i, j = pair_arrays(pairs)
    got = listed_pairs(pairs._replace(i=i, j=j), x, sim.layout.extent, (False, False), scene.cutoff)
    assert got == want
    n = len(x)
    i_in, j_in = np.asarray(pairs.i_in), np.asarray(pairs.j_in)
    live = i_in < n
    assert np.all(kind[i_in[live]] == FLUID) and np.all(kind[j_in[live]] == FLUID)
    fns, role = sim.parts.pair_fns, sim.parts.roles(state)
    assert not bool(fns.needs_rebuild(state.x, pairs, role))
    leaving = int(i_in[0])
    changed = role.at[leaving].set(OUTER)
    assert bool(fns.needs_rebuild(state.x, pairs, changed))
    assert leaving not in set(np.asarray(fns.rebuild(state.x, pairs, changed).i_in).tolist())


def test_the_split_pass_gives_the_rates_of_all_pairs():
    """Inner pairs skip the wall and boundary terms and parked particles are in no pair: the
    rates equal those of all pairs in one list to round-off, and so do the boundary sums
    where they are used (boundary particles). Parked particles take no rates."""
    scene = scenes.vessel(re=0.02, dx=2e-6, dt=None)
    sim = build(scene)
    params = sim.params()
    carry = sim.advance(sim.init(params), params, 20)
    every = sim.parts.pair_fns.allocate(carry.state.x)  # one list, parked particles too
    assert every.i_in is None
    split = sim.parts.fluid_pass(carry.state, carry.pairs, params)
    whole = sim.parts.fluid_pass(carry.state, every, params)
    kind = np.asarray(carry.state.kind)
    used = kind != RESERVE
    boundary = used & (kind != FLUID)
    for name in ("acc", "drho", "bsum", "moment", "v", "rho"):
        a, b = np.asarray(getattr(split, name)), np.asarray(getattr(whole, name))
        rows = boundary if name == "bsum" else used
        np.testing.assert_allclose(
            a[rows], b[rows], rtol=0, atol=1e-12 * np.max(np.abs(b)), err_msg=name
        )
