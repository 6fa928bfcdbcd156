"""Diagnostics on constructed states whose answers are known."""

import numpy as np
import pytest

from sphjax import scenes
from sphjax.analysis import diagnostics
from sphjax.physics.platelets import LINK_CAP
from sphjax.running import config, io
from sphjax.running.simulation import build
from sphjax.state import FLUID

DX = 2e-6


@pytest.fixture(scope="module")
def vessel():
    scene = scenes.vessel(dx=DX, dt=None)
    sim = build(scene)
    return scene, sim, sim.initial_state()


def test_frame_is_the_lattice_layout(vessel):
    scene, sim, _ = vessel
    lay = sim.layout
    assert diagnostics.frame(scene) == pytest.approx((lay.x_in, lay.y_lo, lay.y_hi), abs=1e-15)


def test_wall_gap_on_the_starting_lattice(vessel):
    # fluid particles at cell centres: rows k + 1/2 spacings from the nearer wall, k = 0 ..
    # W / (2 dx) - 1, each row as full as the others
    scene, _, state = vessel
    fluid, gap = diagnostics.wall_gap(scene, state)
    assert np.all(np.asarray(state.kind)[fluid] == FLUID)
    rows = round(scene.geometry.width / DX) // 2
    levels, counts = np.unique(np.round(gap, 9), return_counts=True)
    assert levels == pytest.approx(np.arange(rows) + 0.5, abs=1e-9)
    assert len(set(counts)) == 1


def test_wall_gap_is_negative_inside_a_wall(vessel):
    scene, _, state = vessel
    fluid, _ = diagnostics.wall_gap(scene, state)
    y_lo = diagnostics.frame(scene).y_lo
    x = np.asarray(state.x).copy()
    x[fluid[0], 1] = y_lo - 0.25 * DX  # a quarter spacing into the lower wall
    _, gap = diagnostics.wall_gap(scene, state._replace(x=x))
    assert gap[0] == pytest.approx(-0.25, abs=1e-9)


def test_density_error_is_the_fluid_relative_deviation(vessel):
    scene, _, state = vessel
    kind = np.asarray(state.kind)
    rho0 = scene.fluid.rho0
    wanted = np.linspace(-0.02, 0.03, len(kind))
    rho = np.where(kind == FLUID, rho0 * (1 + wanted), 5 * rho0)  # walls far off: not counted
    fluid, err = diagnostics.density_error(scene, state._replace(rho=rho))
    assert np.array_equal(fluid, np.flatnonzero(kind == FLUID))
    assert err == pytest.approx(wanted[fluid], abs=1e-12)


def test_thrombus_members_are_activated_linked_long_enough(vessel):
    # five fluid particles: a thrombus platelet, one linked 1 ms only (persist 3 ms), one
    # resting but linked, one never linked, and an activated plasma particle
    _, _, state = vessel
    persist, t = 3e-3, 0.01
    n = len(np.asarray(state.kind))
    fluid = np.flatnonzero(np.asarray(state.kind) == FLUID)[:5]
    platelet = np.zeros(n, bool)
    platelet[fluid[:4]] = True
    activation = np.zeros(n)
    activation[fluid[[0, 1, 3, 4]]] = 1.0
    hops = np.full(n, LINK_CAP, np.int32)
    hops[fluid[[0, 1, 2, 4]]] = 1
    since = np.full(n, np.inf)
    since[fluid[[0, 2, 4]]] = t - 5e-3
    since[fluid[1]] = t - 1e-3
    state = state._replace(
        platelet=platelet, activation=activation, hops=hops, linked_since=since, t=np.asarray(t)
    )
    assert np.flatnonzero(diagnostics.thrombus_members(state, persist)).tolist() == [fluid[0]]


def test_window_states_keeps_the_snapshots_in_the_window(vessel, tmp_path):
    scene, _, state = vessel
    config.save(tmp_path / "scene.toml", scene)
    dt = scene.dt
    for k in range(4):
        io.write_snapshot(
            tmp_path, state._replace(t=np.asarray(k * 10 * dt), step=np.asarray(k * 10)), scene
        )
    loaded, states = diagnostics.window_states(tmp_path, (10 * dt, 20 * dt))
    assert loaded == scene
    assert [int(s.step) for s in states] == [10, 20]
    with pytest.raises(ValueError, match="start before its end"):
        diagnostics.window_states(tmp_path, (20 * dt, 10 * dt))
