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
        ({"K_ad": -1.0}, "K_ad must be finite and >= 0"),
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
    assert s.dt == 5e-7 and s.numerics.dx == 1e-6
    assert float(s.params.K_ad) == 9e9 and float(s.params.K_ag) == 4.5e9
    assert float(s.params.inlet_velocity) == pytest.approx(0.01 * 1e-6 / 20e-6)
