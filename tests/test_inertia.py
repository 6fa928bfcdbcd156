"""A scaled inertia (mass scaling, ``Numerics.inertia``): the scaled equations integrated
to the channel flows' tolerance at a dt s times larger, the kick's 1 / s, the limits it
moves and the scenes it refuses.

Tolerances: the channel flows are held to the 1 % of ``test_validation`` against the exact
solution of the scaled equations (nu / s, F / s); the kick is exact to round-off.
"""

import math

import numpy as np
import pytest

from sphjax import scenes
from sphjax.analysis.validate import POISEUILLE_TIMES, validate
from sphjax.running.simulation import build, guard_of
from sphjax.scene import SCALED_ACOUSTIC, SceneError, limits
from sphjax.state import FLUID

S = 10.0


@pytest.mark.parametrize("case", ["poiseuille", "couette"])
def test_channel_flows_with_a_scaled_inertia_within_one_percent_at_s_times_the_step(case):
    plain = scenes.SCENES[case](20)
    scaled = validate(case, 20, inertia=S)
    assert scaled["dt"] == pytest.approx(S * plain.dt, rel=1e-12)  # the viscous limit
    assert scaled["steps"] == round(POISEUILLE_TIMES[-1] / plain.dt)  # as many as unscaled
    for row in scaled["errors"]:
        assert row["l2_rel"] < 0.01, row


def test_the_first_kick_from_rest_is_the_body_force_times_dt_over_s():
    # from rest the lattice's pressure and viscous terms vanish mid-channel, so the first
    # step's velocity there is F dt / s, to round-off
    for s in (1.0, 4.0):
        scene = scenes.poiseuille(20, inertia=s)
        sim = build(scene)
        carry = sim.advance(sim.init(), sim.params(), 1)
        st = carry.state
        y = np.asarray(st.x)[:, 1] - sim.layout.y_lo
        mid = (np.asarray(st.kind) == FLUID) & (np.abs(y / scene.geometry.width - 0.5) < 0.2)
        u = np.asarray(st.v)[mid, 0]
        expected = float(scene.params.body_force[0]) * scene.dt / s
        np.testing.assert_allclose(u, expected, rtol=1e-9)


def test_a_scaled_inertia_moves_the_inertial_limits_and_the_guard_with_its_square_root():
    kw = dict(re=0.01, dx=2e-6, agonist=True, activation="agonist", density_diffusion=0.1)
    one, scaled = scenes.vessel(**kw), scenes.vessel(inertia=S, **kw)
    a, b = limits(one), limits(scaled)
    assert a.keys() == b.keys() >= {"acoustic", "viscous", "spring", "force", "diffusion"}
    for name in ("spring", "force"):
        assert b[name] == pytest.approx(math.sqrt(S) * a[name], rel=1e-12), name
    gain = SCALED_ACOUSTIC * math.sqrt(S)  # within the unscaled scheme's margin
    assert b["acoustic"] == pytest.approx(gain * a["acoustic"], rel=1e-12)
    assert b["viscous"] == pytest.approx(S * a["viscous"], rel=1e-12)
    assert b["diffusion"] == a["diffusion"]  # the agonist's diffusion has no inertia
    assert scaled.c0 == one.c0  # the springs' tension, not the flow's s U^2, sets it here
    g1 = guard_of(one, build(one).layout)
    gs = guard_of(scaled, build(scaled).layout)
    assert gs.c_max == pytest.approx(g1.c_max / math.sqrt(S), rel=1e-12)


@pytest.mark.parametrize(
    ("kw", "says"),
    [
        (dict(inertia=0.5), "inertia must be a finite mass scaling >= 1"),
        (dict(inertia=math.inf), "inertia must be a finite mass scaling >= 1"),
        (dict(re=0.03, inertia=10.0, density_diffusion=0.1), "use inertia <= 3.33"),
        (dict(inertia=10.0), "add density_diffusion"),
    ],
)
def test_a_scaled_inertia_outside_the_stokes_regime_or_undamped_is_refused(kw, says):
    with pytest.raises(SceneError, match=says.replace("(", r"\(")):
        scenes.vessel(**{"re": 0.01, "dx": 2e-6, **kw})
