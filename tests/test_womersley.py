"""Pulsatile drive (``drive.pulse``) and plane Womersley flow (``analytic.womersley``).

The SPH tolerance is the 1 % relative L2 error of the steady channels at 20 particles
across; measured: 0.39 % (alpha 1) and 0.40 % (alpha 10), most of it the steady part's
0.40 % (docs/validation.md). The oscillating part alone: 0.40 % and 3.7 % (its Stokes
layer, sqrt(2 nu / omega) = 1.4 spacings at alpha 10, is barely resolved; docs/pulsatile.md).
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphjax import cli, scenes
from sphjax.analysis import analytic
from sphjax.analysis.validate import validate
from sphjax.physics import drive, inflow
from sphjax.running.simulation import build
from sphjax.scene import SceneError
from sphjax.state import FLUID, INLET, Params

W, F, NU = 1e-3, 1e-4, 1e-6


def _period(alpha):
    return 2 * math.pi / (NU * (2 * alpha / W) ** 2)


@pytest.mark.parametrize("alpha", [0.3, 1.0, 10.0])
def test_womersley_solves_the_pde_and_holds_at_the_walls(alpha):
    # du/dt = F (1 + a sin omega t) + nu d2u/dy2 by fourth-order central differences
    a, period = 0.7, _period(alpha)
    u = lambda y, t: analytic.womersley(y, t, W, F, NU, a, period)  # noqa: E731
    y = np.linspace(0.05, 0.95, 37) * W
    hy, ht = 1e-3 * W, 1e-3 * period
    for t in np.array([0.0, 0.13, 0.5, 0.81]) * period:
        u_t = (-u(y, t + 2 * ht) + 8 * u(y, t + ht) - 8 * u(y, t - ht) + u(y, t - 2 * ht)) / (
            12 * ht
        )
        u_yy = (
            -u(y + 2 * hy, t)
            + 16 * u(y + hy, t)
            - 30 * u(y, t)
            + 16 * u(y - hy, t)
            - u(y - 2 * hy, t)
        ) / (12 * hy**2)
        residual = u_t - F * (1 + a * math.sin(2 * math.pi * t / period)) - NU * u_yy
        assert np.max(np.abs(residual)) < 1e-7 * F, (t, np.max(np.abs(residual)) / F)
        assert np.all(np.abs(u(np.array([0.0, W]), t)) < 1e-12 * F * W**2 / NU)


def test_womersley_is_periodic_and_reduces_to_poiseuille():
    y = np.linspace(0, W, 41)
    period = _period(3.0)
    u = analytic.womersley(y, 0.3 * period, W, F, NU, 1.0, period)
    again = analytic.womersley(y, 7.3 * period, W, F, NU, 1.0, period)
    np.testing.assert_allclose(again, u, rtol=0, atol=1e-12 * np.max(np.abs(u)))
    steady = analytic.poiseuille(y, 100.0, W, F, NU)  # the start-up series, long after
    for a, t_period in ((0.0, period), (1.0, 0.0)):
        np.testing.assert_allclose(
            analytic.womersley(y, 0.3, W, F, NU, a, t_period), steady, rtol=1e-12, atol=1e-20
        )
    # quasi-steady at small alpha: Poiseuille times the waveform
    slow = _period(0.01)
    t = 0.2 * slow
    g = 1 + math.sin(2 * math.pi * t / slow)
    np.testing.assert_allclose(
        analytic.womersley(y, t, W, F, NU, 1.0, slow), g * steady, rtol=1e-3, atol=1e-4 * F
    )


def test_pulse_waveform_and_its_gradient_at_a_steady_period():
    p = Params(pulse_amplitude=0.5, pulse_period=2.0)
    assert float(drive.pulse(p, 0.5)) == pytest.approx(1.5)
    assert float(drive.pulse(p, 1.5)) == pytest.approx(0.5)
    assert float(drive.pulse(p._replace(pulse_period=0.0), 0.5)) == 1.0
    assert float(drive.pulse(Params(), 0.5)) == 1.0
    grads = jax.grad(
        lambda a, T: drive.pulse(Params(pulse_amplitude=a, pulse_period=T), 0.3), (0, 1)
    )
    for a, T in ((0.5, 0.0), (0.5, 2.0), (0.0, 0.0)):
        da, dT = grads(jnp.asarray(a), jnp.asarray(T))
        assert np.isfinite(float(da)) and np.isfinite(float(dT))
    assert drive.peak(0.5, 2.0) == 1.5 and drive.peak(0.5, 0.0) == 1.0


@pytest.mark.parametrize("alpha", [1.0, 10.0])
def test_sph_matches_womersley_within_one_percent(alpha):
    result = validate("womersley", 20, alpha=alpha)
    assert result["alpha"] == pytest.approx(alpha)
    assert result["steps_per_period"] >= 50 and len(result["errors"]) == 16
    assert result["l2_rel"] <= 0.01, result["l2_rel"]
    assert result["l2_rel_oscillation"] <= (0.01 if alpha == 1.0 else 0.05)


def _run(sim, params, steps=40):
    carry = sim.advance(sim.init(params), params, steps)
    return carry.state


def test_zero_amplitude_steps_exactly_as_the_steady_drive():
    # a = 0 with a period, or a period of 0 with an amplitude: g = 1 exactly
    sim = build(scenes.poiseuille(10))
    steady = _run(sim, sim.params())
    for change in ({"pulse_period": 0.3}, {"pulse_amplitude": 0.0, "pulse_period": 0.0}):
        s = _run(sim, sim.params(**change))
        for name in ("x", "v", "rho", "acc", "drho"):
            np.testing.assert_array_equal(getattr(s, name), getattr(steady, name), name)


def test_the_force_of_a_kick_acts_at_the_time_of_that_kick():
    # kick-drift-kick: a^{n+1} is taken at t^{n+1}; T = 4 dt puts g(dt) at its peak 1 + a
    # while g(0) = 1. At rest on the lattice the interior fluid feels the body force alone.
    for integrator, expected in (("kdk", 1.5), ("euler", 1.0)):
        scene = scenes.poiseuille(10, integrator=integrator)
        scene = scene.replace(scales=dataclasses.replace(scene.scales, acceleration=1.5 * F))
        sim = build(scene)
        params = sim.params(pulse_amplitude=0.5, pulse_period=4 * scene.dt)
        s = _run(sim, params, 1)
        y = np.asarray(s.x[:, 1]) - sim.layout.y_lo
        middle = (np.asarray(s.kind) == FLUID) & (np.abs(y - W / 2) < 0.3 * W)
        np.testing.assert_allclose(np.asarray(s.acc)[middle, 0], expected * F, rtol=1e-6)


def test_the_pulsatile_inlet_moves_with_the_waveform():
    scene = scenes.vessel(
        re=0.03,
        dx=2e-6,
        length=40e-6,
        injury_start=10e-6,
        injury_length=10e-6,
        platelet_density=None,
        pulse_amplitude=0.5,
        pulse_period=1e-4,
    )
    sim = build(scene)
    params = sim.params()
    s = _run(sim, params, 60)
    lay = sim.layout
    inlet = np.asarray(s.kind) == INLET
    g = 1 + 0.5 * math.sin(2 * math.pi * float(s.t) / 1e-4)
    u = float(scene.params.inlet_velocity) * g
    speed = inflow.profile("poiseuille", lay.y_lo, lay.y_hi)(s.x[inlet, 1], u)
    np.testing.assert_allclose(np.asarray(s.v)[inlet, 0], np.asarray(speed), rtol=1e-12)
    assert abs(g - 1) > 0.1  # the sample is away from the mean


@pytest.mark.parametrize(
    "change, message",
    [
        ({"pulse_amplitude": -0.5}, "pulse_amplitude must be >= 0"),
        ({"pulse_period": -1.0}, "pulse_period must be >= 0"),
        ({"pulse_amplitude": math.nan}, "pulse_amplitude must be a finite number"),
        ({"pulse_amplitude": 1.0, "pulse_period": 1.0}, "peak body force 0.0002 m/s"),
    ],
)
def test_bad_pulses_are_refused(change, message):
    scene = scenes.poiseuille(10)
    with pytest.raises(SceneError, match=message):
        scene.replace(params=scene.params._replace(**change))
    with pytest.raises(SceneError, match=message):
        build(scene).check(scene.params._replace(**change))


def test_pulsatile_scenes_cover_their_peak():
    scenes.womersley(10, alpha=1.0, amplitude=2.0)  # the flow reverses in a periodic channel
    vessel = scenes.vessel(dx=2e-6, pulse_amplitude=1.0, pulse_period=0.01)
    assert vessel.scales.velocity == pytest.approx(2 * 1.5 * float(vessel.params.inlet_velocity))
    with pytest.raises(SceneError, match="inflow backwards"):
        scenes.vessel(dx=2e-6, pulse_amplitude=1.5, pulse_period=0.01)
    steady = scenes.vessel(dx=2e-6)
    with pytest.raises(SceneError, match="peak inlet or wall velocity"):
        steady.replace(params=steady.params._replace(pulse_amplitude=1.0, pulse_period=0.01))
    with pytest.raises(SceneError, match="alpha must be a positive number"):
        scenes.womersley(alpha=0.0)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "vessel", "--pulse-amplitude", "0.5"], "needs both --pulse-amplitude"),
        (["run", "vessel", "--pulse-amplitude", "2", "--pulse-period", "0.01"], "backwards"),
        (["run", "poiseuille", "--pulse-period", "1"], "does not use --pulse-period"),
        (["run", "vessel", "--pulse-period", "-1"], "is not a time >= 0"),
    ],
)
def test_the_command_line_refuses_bad_pulses(argv, message, capsys, tmp_path):
    try:
        code = cli.main([*argv, "--out", str(tmp_path / "run")])
    except SystemExit as exit:
        code = exit.code
    assert code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
