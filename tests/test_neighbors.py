"""Pair lists: exactly the brute-force pair set, and no pair dropped on overflow."""

import dataclasses

import jax.numpy as jnp
import numpy as np

from sphjax import build, scenes
from sphjax.neighbors import Pairs, wrap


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
