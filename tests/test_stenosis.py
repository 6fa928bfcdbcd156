"""Walls that are not straight: the lumen's distances and normals, the wall rules on a
sloped surface, the refitted lattice, and the flow through a constriction against
lubrication theory."""

import jax.numpy as jnp
import numpy as np
import pytest

from sphjax import scenes
from sphjax.physics import walls
from sphjax.physics.fluid import equation_of_state
from sphjax.physics.lumen import Lumen, lubrication_flux, periodic_pressure
from sphjax.running.simulation import build
from sphjax.scene import SceneError
from sphjax.state import FLUID, WALL

UM = 1e-6
# the severest vessel constriction of the docs: 50 %, 30 um long, in a 20 um vessel
SEVERE = Lumen(0.0, 20 * UM, 0.5, 50 * UM, 30 * UM)


def _nearest_on_curve(lumen: Lumen, point) -> float:
    """The distance from ``point`` to the lower surface, by brute force along the curve."""
    xs = np.linspace(point[0] - 10 * UM, point[0] + 10 * UM, 200001)
    lo = lumen.walls(xs, np)[0]
    return float(np.min(np.hypot(xs - point[0], lo - point[1])))


@pytest.mark.parametrize("d_um, bound_um", [(1.0, 0.005), (4.0, 0.075)])
def test_distance_to_a_curved_wall_within_its_stated_error(d_um, bound_um):
    # lumen docstring: the tangent's distance is off by kappa (d sin theta)^2 / 2, measured
    # there as 0.005 um at d = 1 um and 0.075 um at 4 um on this constriction
    xs = np.linspace(30, 70, 81) * UM
    lo, _, slope, _ = SEVERE.walls(xs, np)
    x = np.stack([xs, lo + d_um * UM * np.sqrt(1 + slope**2)], -1)
    d_lo, n_lo, _, _ = SEVERE.surfaces(x, np)
    np.testing.assert_allclose(d_lo, d_um * UM, rtol=1e-12)
    true = np.array([_nearest_on_curve(SEVERE, p) for p in x])
    assert np.max(np.abs(true - d_um * UM)) <= bound_um * UM * 1.01
    tangent = np.stack([np.ones_like(slope), slope], -1)
    np.testing.assert_allclose(np.sum(n_lo * tangent, -1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(n_lo, axis=-1), 1.0, rtol=1e-12)


def test_a_straight_lumen_is_the_flat_channel():
    flat = Lumen(1.0, 3.0)
    x = np.array([[0.3, 1.2], [5.0, 2.9], [2.0, 0.5]])
    np.testing.assert_array_equal(flat.clearance(x, np), np.minimum(x[:, 1] - 1, 3 - x[:, 1]))
    np.testing.assert_array_equal(flat.height(x, np), x[:, 1] - 1.0)
    span = (0.0, 1.0)
    gap = np.asarray(flat.to_injury(jnp.asarray(x), span))
    np.testing.assert_array_equal(gap[:, 0], np.clip(x[:, 0], *span) - x[:, 0])


def test_reflection_across_a_sloped_wall_keeps_the_tangential_velocity():
    # a particle 0.1 um inside the lower wall on the constriction's steepest flank
    xf = 50 * UM - 7.5 * UM
    lo, _, slope, _ = SEVERE.walls(np.array([xf]), np)
    n = np.array([-slope[0], 1.0]) / np.hypot(1.0, slope[0])
    x = jnp.asarray([[xf, lo[0]], [xf, lo[0] + 2 * UM]]) - 0.1 * UM * jnp.asarray([n, 0 * n])
    v = jnp.asarray([[3e-3, -1e-3], [3e-3, -1e-3]])
    x1, v1 = walls.reflect(x, v, jnp.asarray([True, True]), SEVERE)
    d1 = SEVERE.surfaces(np.asarray(x1), np)[0]
    n = SEVERE.surfaces(np.asarray(x), np)[1][0]  # the normal at the particle's abscissa
    assert abs(d1[0] - 0.1 * UM) < 1e-3 * UM  # mirrored to the same distance inside
    np.testing.assert_allclose(np.dot(np.asarray(v1[0]), n), 0.0, atol=1e-15)
    t = np.array([n[1], -n[0]])
    np.testing.assert_allclose(np.dot(np.asarray(v1[0]), t), np.dot(np.asarray(v[0]), t))
    np.testing.assert_array_equal(np.asarray(x1[1]), np.asarray(x[1]))  # inside: untouched
    np.testing.assert_array_equal(np.asarray(v1[1]), np.asarray(v[1]))


def test_repulsion_pushes_along_the_normal_within_half_a_spacing():
    dx, c0 = 1 * UM, 0.5
    xf = 45 * UM
    lo, hi, slope, _ = SEVERE.walls(np.array([xf]), np)
    k = np.hypot(1.0, slope[0])
    x = jnp.asarray(
        [[xf, lo[0] + 0.2 * dx * k], [xf, lo[0] + 3 * dx * k], [xf, hi[0] - 0.1 * dx * k]]
    )
    a = np.asarray(walls.repel(jnp.zeros_like(x), x, SEVERE, dx, c0))
    n_lo = np.array([-slope[0], 1.0]) / k
    n_hi = np.array([-slope[0], -1.0]) / k
    np.testing.assert_allclose(a[0], (c0 / dx) ** 2 * 0.3 * dx * n_lo, rtol=1e-9)
    np.testing.assert_array_equal(a[1], 0.0)
    np.testing.assert_allclose(a[2], (c0 / dx) ** 2 * 0.4 * dx * n_hi, rtol=1e-9)


@pytest.mark.parametrize("eccentricity", [0.0, 1.0])
def test_the_stenosed_vessel_lays_its_particles_along_the_walls(eccentricity):
    dx = 2 * UM
    scene = scenes.vessel(
        dx=dx, stenosis=0.5, stenosis_eccentricity=eccentricity, platelet_density=None
    )
    lay = build(scene).layout
    lumen = lay.lumen
    clearance = lumen.clearance(lay.x, np)
    fluid, wall = lay.kind == FLUID, lay.kind == WALL
    # the first fluid particle of each column dx / 2 from each surface along the normal
    # (within the tangent's error), every wall particle outside the lumen
    assert clearance[fluid].min() >= 0.5 * dx - 0.01 * UM
    assert clearance[wall].max() < 0
    assert clearance[wall].min() > -scene.geometry.wall_layers * dx
    gaps = np.linalg.norm(lay.x[:, None] - lay.x[None], axis=-1) + np.eye(len(lay.x))
    assert gaps.min() > 0.9 * dx  # no two particles closer than the columns' spacing
    throat = fluid & (np.abs(lay.x[:, 0] - lumen.centre) < 0.5 * dx)
    ys = np.sort(lay.x[throat, 1])
    n = len(ys)  # the throat's fluid column: (1 - s) W / dx particles, spacing within bound
    assert n == round(0.5 * scene.geometry.width / dx)
    np.testing.assert_allclose(np.diff(ys), dx, rtol=1 / (2 * (n - 1)))
    outside = np.abs(lay.x[:, 0] - lumen.centre) > 0.5 * lumen.length + dx
    straight = build(scenes.vessel(dx=dx, platelet_density=None)).layout
    far = np.abs(straight.x[:, 0] - lumen.centre) > 0.5 * lumen.length + dx
    np.testing.assert_array_equal(np.sort(lay.x[outside], 0), np.sort(straight.x[far], 0))


def test_an_eccentric_constriction_narrows_one_wall_by_the_same_width():
    # e = 1: the lower wall takes the whole narrowing, the upper stays flat; e = -1 the
    # other way round; the width h(x), and with it lubrication theory, does not depend on e
    xs = np.linspace(30, 70, 81) * UM
    lower, upper = SEVERE._replace(eccentricity=1.0), SEVERE._replace(eccentricity=-1.0)
    lo, hi, slope_lo, slope_hi = lower.walls(xs, np)
    np.testing.assert_array_equal(hi, SEVERE.y_hi)
    np.testing.assert_array_equal(slope_hi, 0.0)
    np.testing.assert_allclose(lo, 0.5 * 20 * UM * lower.bump(xs, np)[0], rtol=1e-12)
    np.testing.assert_allclose(lower.width(xs, np), SEVERE.width(xs, np), rtol=1e-12)
    np.testing.assert_allclose(upper.width(xs, np), SEVERE.width(xs, np), rtol=1e-12)
    np.testing.assert_array_equal(upper.walls(xs, np)[0], SEVERE.y_lo)
    # the normals are the surfaces' own: across the sloped lower wall, straight down above
    x = np.stack([xs, lo + 1 * UM * np.sqrt(1 + slope_lo**2)], -1)
    d_lo, n_lo, d_hi, n_hi = lower.surfaces(x, np)
    np.testing.assert_allclose(d_lo, 1 * UM, rtol=1e-12)
    np.testing.assert_allclose(
        np.sum(n_lo * np.stack([np.ones_like(xs), slope_lo], -1), -1), 0.0, atol=1e-12
    )
    np.testing.assert_array_equal(n_hi, np.tile([0.0, -1.0], (len(xs), 1)))
    np.testing.assert_allclose(d_hi, SEVERE.y_hi - x[:, 1], rtol=1e-12)


def test_a_constriction_that_cannot_be_simulated_is_refused():
    with pytest.raises(SceneError, match="severity"):
        scenes.vessel(dx=2 * UM, stenosis=1.2)
    with pytest.raises(SceneError, match=r"fewer than 4 particles.*severity <= 0.6"):
        scenes.vessel(dx=2 * UM, stenosis=0.7)
    with pytest.raises(SceneError, match="inside the channel"):
        scenes.vessel(dx=2 * UM, stenosis=0.3, stenosis_centre=10 * UM, stenosis_length=30 * UM)
    with pytest.raises(SceneError, match=r"eccentricity 1.5 must lie in \[-1, 1\]"):
        scenes.vessel(dx=2 * UM, stenosis=0.3, stenosis_eccentricity=1.5)
    with pytest.raises(SceneError, match="needs a stenosis"):
        scenes.vessel(dx=2 * UM, stenosis_eccentricity=1.0)


@pytest.mark.parametrize(
    "eccentricity, aspect", [(0.0, 8.0), pytest.param(1.0, 16.0, marks=pytest.mark.slow)]
)
def test_flow_rate_through_a_gentle_constriction_meets_lubrication_theory(eccentricity, aspect):
    # severity 0.3 over 8 widths, both walls alike, or over 16 on the lower wall alone (its
    # slope is twice as steep), 20 across, t = 1 viscous time W^2 / nu (steady to 1e-4).
    # The tolerance: the straight channel's own error at 20 across (0.56 % in flux) plus
    # lubrication theory's O(slope^2), the steeper wall's: (pi s (1 + e) / 2 / aspect)^2 =
    # 0.35 % in both cases, rounded up to 1 %.
    scene = scenes.constriction(
        resolution=20, severity=0.3, aspect=aspect, eccentricity=eccentricity
    )
    sim = build(scene)
    carry = sim.advance(sim.init(), sim.params(), round(1.0 / scene.dt))
    s = carry.state
    fluid = np.asarray(s.kind) == FLUID
    volume = scene.particle_mass / np.asarray(s.rho)[fluid]
    g = scene.geometry
    flux = np.sum(np.asarray(s.v)[fluid, 0] * volume) / g.length
    lumen = sim.layout.lumen
    expected = lubrication_flux(lumen, 1e-4, scene.fluid.nu, 0.0, g.length)
    assert abs(flux / expected - 1) < 0.01
    # the pressure's swing along the period (lubrication, Reynolds): the particles' mean
    # pressure per tenth of the period against the theory's, mean removed, within 5 % of
    # the swing (the binned pressure carries the weakly compressible noise)
    x = np.asarray(s.x)[fluid, 0]
    eos = equation_of_state(scene.fluid.rho0, scene.c0, scene.fluid.gamma)
    p = np.asarray(eos.pressure(s.rho))[fluid]
    bins = np.linspace(0, g.length, 11)
    which = np.digitize(x, bins) - 1
    measured = np.array([p[which == k].mean() for k in range(10)])
    centres = 0.5 * (bins[1:] + bins[:-1])
    theory = 1000.0 * periodic_pressure(lumen, 1e-4, scene.fluid.nu, 0.0, g.length, centres)
    measured, theory = measured - measured.mean(), theory - theory.mean()
    swing = theory.max() - theory.min()
    assert np.max(np.abs(measured - theory)) < 0.05 * swing
