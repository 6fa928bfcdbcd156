"""Bad input is refused with a message that says what to change."""

import pytest

from sphjax import scenes
from sphjax.scene import SceneError


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"dx": -1e-6}, "dx must be a positive"),
        ({"dx": 0.0}, "dx must be a positive"),
        ({"dt": -5e-7}, "dt must be a positive"),
        ({"nu": 0.0}, "nu .* must be a positive"),
        ({"dx": 0.7e-6}, "not a whole number of spacings"),
        ({"platelet_fraction": 1.5}, r"platelet fraction must lie in \[0, 1\]"),
        ({"platelet_fraction": -0.1}, r"platelet fraction must lie in \[0, 1\]"),
        ({"dt": 1e-3}, "exceeds the .* stability limit"),
        ({"injury_start": 120e-6}, "injury"),
        ({"wall_layers": 2}, "wall_layers = 2 is thinner"),
        ({"K_ad": -1.0}, "K_ad must be >= 0"),
        ({"kernel": "gauss"}, "kernel 'gauss' is unknown"),
        ({"inlet_profile": "parabolic"}, "inlet_profile 'parabolic' is unknown: choose"),
    ],
)
def test_vessel_refuses(kwargs, match):
    with pytest.raises(SceneError, match=match):
        scenes.vessel(**kwargs)


def test_force_allows_unstable_dt():
    scene = scenes.vessel(dt=1e-3, force=True)
    assert scene.dt == 1e-3


def test_dt_limit_message_says_how_to_fix():
    with pytest.raises(SceneError) as err:
        scenes.poiseuille(20, dt=1.0)
    text = str(err.value)
    assert "use dt <=" in text and "--force" in text


def test_paper_defaults():
    s = scenes.vessel()
    assert s.geometry.length == 130e-6 and s.geometry.width == 20e-6
    assert s.geometry.injury == (40e-6, 30e-6) and s.geometry.wall_layers == 4
    assert s.numerics.dx == 1e-6
    assert float(s.params.K_ad) == 9e9 and float(s.params.K_ag) == 4.5e9
    assert float(s.params.inlet_velocity) == pytest.approx(0.01 * 1e-6 / 20e-6)


def test_sound_speed_holds_the_springs_tension():
    # Morris's c^2 >= F L / delta with the tension of a bond at full stretch, K s d
    # (s = |d - r0|): with the flow's scales alone (0.44 m/s at Re 0.01) the densest fluid
    # particle reached |rho / rho0 - 1| = 3.5 % at Re 0.03, dx = 2 um, within 0.08 s, and
    # with K s^2 (0.95 m/s) thrombus platelets 6.3 % over 0.2 s.
    for re in (0.01, 0.03):
        s = scenes.vessel(re=re, dx=2e-6)
        k, stretch, d = 9e9, 1e-6, 3e-6  # K_ad; |d_ad - r0| = |d_ag - r0|; d_ad = d_ag
        assert s.c0**2 * s.fluid.delta == pytest.approx(k * stretch * d, rel=1e-12)
        plasma = scenes.vessel(re=re, dx=2e-6, platelet_density=None)
        assert plasma.c0 < s.c0  # the flow's own scales alone give less
    assert scenes.vessel(K_ad=0.0, K_ag=0.0).c0 == scenes.vessel(platelet_density=None).c0
    assert scenes.vessel().c0 == pytest.approx(1.6432, rel=1e-4)
    assert scenes.vessel().dt == pytest.approx(0.25 * 2e-6 / 1.6432, rel=1e-4)  # acoustic
    # the paper's dt = 5e-7 s at dx = 1 um is refused at that c0, kept below c0 = 1 m/s
    with pytest.raises(SceneError, match="acoustic stability limit"):
        scenes.vessel(dt=5e-7)
    assert scenes.vessel(dt=5e-7, c0=0.95).dt == 5e-7
