"""Observables on hand-built configurations whose answers are known."""

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_platelets import SCENE, UM, P, configuration

from sphjax.analysis import observables
from sphjax.physics import platelets
from sphjax.state import FLUID, OUTLET, WALL


def thrombus_scene():
    """Injured wall row at y = -0.5 um (surface y = 0) from x = 0 to 20 um, and:

    - a chain of activated platelets at x = 10, heights 1, 3.5, 6 um (steps 2.5 <= d_ag):
      the thrombus; only the first is within d_ad = 3 um of the wall;
    - a pair of activated platelets at height 15 um, 2 um apart: one embolus of two;
    - a single activated platelet at (40, 10): an embolus of one;
    - distractors: a resting platelet touching the thrombus top, an 'activated' plasma
      particle, an activated platelet already in the outlet buffer.
    """
    wall = [[x, -0.5] for x in range(0, 21)]
    pts = wall + [
        [10, 1],
        [10, 3.5],
        [10, 6],
        [30, 15],
        [32, 15],
        [40, 10],
        [10, 8.5],
        [5, 5],
        [50, 5],
    ]
    nw = len(wall)
    kind = [WALL] * nw + [FLUID] * 8 + [OUTLET]
    platelet = [False] * nw + [True] * 7 + [False, True]
    act = [0] * nw + [1, 1, 1, 1, 1, 1, 0, 1, 1]
    return configuration(
        pts,
        kind=kind,
        platelet=platelet,
        injured=[True] * nw + [False] * 9,
        activation=act,
        span=(0, 20),
    )


def linked(lay, state):
    """The state with its links relaxed (``platelets.link``, as the step does) and held
    for 1 s: every linked platelet is part of the thrombus."""
    fns = platelets.platelet_fns(SCENE, lay)
    pairs = fns.allocate(state.x, 0, state.platelet)
    link = jax.jit(fns.link)
    for _ in range(platelets.LINK_CAP):
        state = link(state, pairs, P)
    return state._replace(t=jnp.asarray(1.0))


def test_thrombus_counts_and_height():
    lay, state = thrombus_scene()
    obs = observables.thrombus(linked(lay, state), lay, P)
    assert obs["height"] == pytest.approx(6 * UM, rel=1e-12)
    assert obs["adhered"] == 1
    assert obs["thrombus"] == 3
    assert obs["activated"] == 6
    assert obs["embolised"] == 3
    assert obs["largest_embolus"] == 2


def test_detached_thrombus_is_embolised():
    lay, state = thrombus_scene()
    x = state.x.at[21:24, 1].add(10 * UM)  # lift the whole chain off the wall
    obs = observables.thrombus(linked(lay, state._replace(x=x)), lay, P)
    assert obs["height"] == 0.0 and obs["adhered"] == 0 and obs["thrombus"] == 0
    assert obs["embolised"] == 6 and obs["largest_embolus"] == 3


def test_no_platelets_activated():
    lay, state = thrombus_scene()
    rest = state._replace(activation=jnp.zeros_like(state.activation))
    obs = observables.thrombus(linked(lay, rest), lay, P)
    assert obs["height"] == 0.0 and obs["activated"] == 0 and obs["embolised"] == 0


def test_velocity_profile_and_flux_on_a_lattice():
    # 20 rows x 30 columns, dx = 1 um, u = 6 U s (1 - s): the profile is returned exactly and
    # the flux is the midpoint rule of the parabola: U D (1 + 1/(2 n^2)) for n rows
    dx, n, U = 1 * UM, 20, 1e-3
    xs, ys = np.meshgrid((np.arange(30) + 0.5) * dx, (np.arange(n) + 0.5) * dx, indexing="ij")
    pts = np.stack([xs.ravel(), ys.ravel()], -1) / UM
    lay, state = configuration(pts)
    lay = lay._replace(x_out=30 * dx, y_hi=n * dx)
    s = state.x[:, 1] / (n * dx)
    state = state._replace(v=jnp.stack([6 * U * s * (1 - s), 0 * s], -1))
    y, u = observables.velocity_profile(state, lay, (0.0, 30 * dx), n)
    sc = y / (n * dx)
    np.testing.assert_allclose(u, 6 * U * sc * (1 - sc), rtol=1e-12)
    _, q = observables.volume_flux(state, lay, dx, 3)
    np.testing.assert_allclose(q, U * n * dx * (1 + 1 / (2 * n**2)), rtol=1e-12)


def test_packing_counts_a_bodys_members_and_is_one_for_a_solid_block():
    g = np.arange(-5, 6) * UM  # a 11 x 11 lattice of fluid particles, 1 um apart
    x = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    n, r2 = len(x), observables.PACKING_RADIUS**2
    kind = np.full(n, FLUID)
    one = SimpleNamespace(x=x, kind=kind, body=None)
    origin = int(np.argmin(np.sum(x**2, 1)))
    held = np.zeros(n, bool)
    held[origin] = True
    # one held platelet among plasma: 1 of the particles within the radius
    assert observables.packing(one, held, x) == 1 / np.sum(np.sum(x**2, 1) < r2)
    # a 2 x 2 body anchored there: its 4 members count, around its centroid
    members = np.flatnonzero(np.all((x >= -1e-12) & (x <= UM + 1e-12), 1))
    body = np.full(n, n)
    body[members] = origin
    centres = x.copy()
    centres[members] = x[members].mean(0)
    near = np.sum(np.sum((x - centres[origin]) ** 2, 1) < r2)
    assert len(members) == 4
    assert (
        observables.packing(SimpleNamespace(x=x, kind=kind, body=body), held, centres) == 4 / near
    )
    # a solid block of thrombus platelets: 1; no thrombus: no packing
    assert observables.packing(one, np.ones(n, bool), x) == 1.0
    assert observables.packing(one, np.zeros(n, bool), x) is None
