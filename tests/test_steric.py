"""The platelets' steric contact (``sphjax.physics.steric``, ``Platelets.steric``): the force follows
its law, off it leaves the model as it was, on it the sound speed leaves out the springs'
tension, and it holds a bonded cluster near the rest distance r0."""

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import cKDTree
from test_platelets import P, configuration, springs

import sphjax
from sphjax import scenes
from sphjax.physics import platelets
from sphjax.scene import (
    Fluid,
    Geometry,
    Numerics,
    Platelets,
    Scales,
    Scene,
    SceneError,
    limits,
    spring_scale,
)
from sphjax.state import Params

UM = 1e-6
K_MAX = 9.0e9  # the paper's K_ad, the stiffer spring (1/s^2)


def test_the_contact_follows_its_law():
    # resting platelets 1.5 um apart (0.5 um inside r0 = 2 um), one 2.5 um from the first
    # (outside r0), one 0.6 um above the lower wall (0.4 um inside r0 / 2) and one 1.2 um
    # above it (outside): no spring acts between resting platelets, so what the contact
    # adds is all the force there is
    pts = [[10, 10], [11.5, 10], [10, 12.5], [20, 0.6], [30, 1.2]]
    lay, state = configuration(pts)
    plain, _ = springs(lay, state, scene=scenes.vessel(dx=2e-6))
    for c in (1.0, 10.0):
        acc, _ = springs(lay, state, scene=scenes.vessel(dx=2e-6, steric=c))
        assert np.array_equal(plain, np.zeros_like(plain))
        k = c * K_MAX
        expected = np.zeros_like(acc)
        expected[0] = [-k * 0.5 * UM, 0.0]  # pushed apart along the line of centres
        expected[1] = [k * 0.5 * UM, 0.0]
        expected[3] = [0.0, k * 0.4 * UM]  # pushed off the wall along its normal
        # round-off of K_c x overlap (~1e3-1e5 m/s^2) from positions of ~1e-5 m; the
        # test's padding particles lie beyond the lumen (500 um up), where no fluid can be
        n = len(pts)
        assert np.allclose(acc[:n], expected[:n], rtol=1e-9, atol=1e-9 * k * UM)


def test_off_it_compiles_none_of_it_and_keeps_the_springs_sound_speed():
    for dx in (2e-6, 1e-6):
        scene = scenes.vessel(dx=dx)
        assert scene.platelets.steric == 0.0
        sub = platelets._subset(scene, sphjax.build(scene).layout)
        assert sub.contact is None  # the step holds nothing of the contact
        # c0 from the springs' tension K s d (the paper's K_ad, s = d - r0 = 1 um, d = 3 um)
        # and dt from the limits, to the bit
        tension = K_MAX * (3e-6 - 2e-6) * 3e-6
        assert spring_scale(scene) == tension
        c2 = max(scene.scales.pressure / 1000.0, tension, scene.scales.velocity**2)
        assert scene.c0 == math.sqrt(c2 / 0.01)
        assert "steric" not in limits(scene)
        assert scene.dt == 0.25 * scene.numerics.h / scene.c0
    # the pass of the springs alone: a configuration in contact gets no contact force
    lay, state = configuration([[10, 10], [11.5, 10], [20, 0.6]], activation=[1, 1, 0])
    acc, act = springs(lay, state, scene=scenes.vessel(dx=2e-6))
    fns = platelets.platelet_fns(scenes.vessel(dx=2e-6, steric=1.0), lay)
    on, _ = fns.forces(state, fns.allocate(state.x, 0, state.platelet), P)
    assert not np.array_equal(np.asarray(on), acc)  # on, the contact does act here
    pull = 4.5e9 * (1.5e-6 - 2e-6)  # the aggregation spring alone, compressed 0.5 um
    assert acc[0, 0] == pytest.approx(pull, rel=1e-12) and acc[2, 1] == 0.0


@pytest.mark.parametrize("dx", [2e-6, 1e-6])
@pytest.mark.parametrize("re", [0.01, 0.03])
def test_on_the_sound_speed_is_the_flows_alone(dx, re):
    tension = scenes.vessel(re=re, dx=dx)
    steric = scenes.vessel(re=re, dx=dx, steric=1.0)
    plasma = scenes.vessel(re=re, dx=dx, platelet_density=None)
    assert spring_scale(steric) == 0.0
    assert steric.c0 == plasma.c0 < tension.c0  # 0.44 / 0.77 m/s against 1.64 m/s
    lim = limits(steric)
    # at c = 1 the contact's limit is the springs': it sets no tighter dt
    assert lim["steric"] == lim["spring"]
    assert steric.dt == min(lim.values()) > tension.dt


def test_the_contact_is_refused_where_platelets_would_overlap_and_its_bounds_hold():
    # one-particle platelets at dx = 1 um lie 1 um apart on the lattice, inside r0
    with pytest.raises(SceneError, match="overlap at t = 0"):
        scenes.vessel(dx=1e-6, steric=1.0, platelet_area=0.0)
    with pytest.raises(SceneError, match="steric must be a number >= 0"):
        scenes.vessel(dx=2e-6, steric=-1.0)
    with pytest.raises(SceneError, match="steric acts on platelets"):
        scenes.vessel(steric=1.0, platelet_density=None)
    scene = scenes.vessel(dx=2e-6, steric=1.0)
    sim = sphjax.build(scene)
    # twice the springs would need c0 = 2.3 m/s under the tension rule; with the contact the
    # sound speed does not bound them, but the step still does (sqrt(K) dt <= 0.16)
    with pytest.raises(SceneError, match="spring limit"):
        sim.check(sim.params(K_ad=2 * K_MAX))
    sim.check(sim.params(K_ad=0.5 * K_MAX))


def box(dx: float, c: float) -> Scene:
    """A periodic square of plasma at rest, 20 um across, with the paper's springs, at the
    sound speed the vessel's flow needs at Re 0.01 (0.44 m/s), dt from the limits; its
    platelets of (2 um)^2 are placed by ``cluster`` (at dx = 1 um, 2 x 2 bodies)."""
    return Scene(
        name="box",
        geometry=Geometry(length=20e-6, width=20e-6, wall_layers=0),
        numerics=Numerics(dx=dx, h_ratio=2.0, kernel="wendland"),
        scales=Scales(velocity=1e-4, length=20e-6),
        fluid=Fluid(c0=scenes.vessel(platelet_density=None).c0),
        params=Params(),
        platelets=Platelets(density=0.0, steric=c),
    )


def cluster(sim, state):
    """The state with a 3 x 3 block of touching, activated platelets (bodies of k x k
    particles, ``bodies.tile``) in the middle of the box, and the block's anchors."""
    dx = sim.scene.numerics.dx
    k = sim.scene.platelets.side(dx)
    x, n = np.asarray(state.x), len(state.x)
    members, centres = sphjax.physics.bodies.tile(x, np.asarray(state.kind), k, dx)
    d = np.abs(centres - x.mean(0))
    block = np.argsort(np.max(d, 1) + 1e-3 * np.sum(d, 1))[:9]
    anchors = members[block, 0]
    plate = np.zeros(n, bool)
    plate[anchors] = True
    flags = jnp.asarray(plate)
    state = state._replace(platelet=flags, activation=flags.astype(state.x.dtype))
    if k == 1:
        return state, anchors
    body, offset = np.full(n, n, np.int32), np.zeros((n, 2))
    body[members[block]] = anchors[:, None]
    offset[members[block]] = x[members[block]] - centres[block][:, None, :]
    return state._replace(body=jnp.asarray(body), offset=jnp.asarray(offset)), anchors


def closest(sim, state, anchors) -> float:
    """The smallest centre distance between the platelets of ``anchors``, in r0 (the
    cluster lies well inside the periodic box)."""
    x = np.asarray(sphjax.physics.bodies.points(state))[anchors]
    d, _ = cKDTree(x).query(x, 2)
    return float(d[:, 1].min() / 2e-6)


@pytest.mark.slow  # ~70-100 s on a loaded 2-core machine: two compiles of each spacing
@pytest.mark.parametrize("dx", [2e-6, 1e-6])
def test_a_bonded_cluster_is_held_near_r0(dx):
    # touching platelets r0 apart, their diagonal bonds (2.83 um < d = 3 um) stretched
    # 0.83 um: the bonds pull the cluster together and, without a contact, only the fluid
    # at the flow's sound speed holds it. A lattice of such squares held by its springs
    # alone (compressed side bonds K_ag + K_c, stretched diagonals K_ag) contracts to
    # lambda = (k1 + sqrt(2) k2) / (k1 + 2 k2) of r0: 0.805 without the contact, 0.975
    # with c = 10 (K_c = 20 K_ag); the fluid only helps, and a cluster's edge carries up to
    # twice the lattice's overlap (measured: the closest pair at 0.970 r0 with the contact
    # and 0.75 r0 without at dx = 2 um, 0.978 and 0.918 r0 between 2 x 2 bodies at 1 um)
    k1, k2 = 4.5e9 + 10 * K_MAX, 4.5e9
    lam = (k1 + math.sqrt(2) * k2) / (k1 + 2 * k2)
    held, squeezed = {}, {}
    for c in (0.0, 10.0):
        sim = sphjax.build(box(dx, c))
        params = sim.params()
        state, anchors = cluster(sim, sim.initial_state(params))
        assert closest(sim, state, anchors) == pytest.approx(1.0, abs=1e-9)  # r0 at t = 0
        carry = sim.advance(sim.init(params, state=state), params, 300)
        held[c] = closest(sim, carry.state, anchors)
        squeezed[c] = np.abs(np.asarray(carry.state.rho) / 1000.0 - 1.0).max()
    # the overlap of the springs-only lattice falls by (1 - 0.975) / (1 - 0.805) = 0.13 with
    # the contact; the densest particle by less, since the flow's own 1 % stays (measured:
    # 8.3 -> 3.0 % at dx = 1 um, 3.7 -> 1.2 % at 2 um)
    assert squeezed[10.0] < 0.5 * squeezed[0.0]
    assert held[10.0] >= 1.0 - 2.0 * (1.0 - lam)
    assert held[0.0] < 1.0 - 2.0 * (1.0 - lam)  # without the contact the cluster is squeezed


def test_the_contact_is_written_with_its_scene():
    scene = scenes.vessel(dx=2e-6, steric=1.0)
    text = sphjax.running.config.dumps(scene)
    assert "steric = 1.0" in text
    assert sphjax.running.config.loads(text) == scene
    assert dataclasses.replace(scene.platelets, steric=0.0) == scenes.vessel(dx=2e-6).platelets
