"""Batched sweeps: members equal the same runs alone, sharding changes nothing, gradients add.

Tolerances. A member differs from its run alone only in the steps at which its pair lists
are rebuilt (the batch rebuilds when any member needs it), which reorders the pair sums.
Each step's velocity increment is a sum of K pressure terms of size ~ c0^2 delta dt / h (K
the neighbours within the support, ~50 here) that cancel to ~1e-9 m/s; reordering a sum of
K terms changes it by up to ~K eps of a term, so after n steps
|dv| <= n K eps c0^2 delta dt / h (~2e-15 m/s here, against velocities of ~1e-3 m/s)
and |dx| <= n dt |dv|.
Density rates are smaller still; rho gets n eps rho0. Activation is a hard rule (0 or 1):
equal.
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sphjax
from sphjax import cli
from sphjax.analysis.observables import differentiable
from sphjax.running import io
from sphjax.running.runner import observe
from sphjax.running.study import seeded as sweep_seeded
from sphjax.running.sweep import (
    batched,
    batched_rollout,
    batching,
    check,
    member,
    member_params,
    re_sweep,
    sweep,
)
from sphjax.scene import SceneError

RE = (0.01, 0.02, 0.03)
TINY = dict(
    length=20e-6,
    width=10e-6,
    injury_start=5e-6,
    injury_length=10e-6,
    dx=2e-6,
    platelet_fraction=0.3,  # enough platelets on the injury that some adhere within the run
    paper_rules=True,  # a random start: platelets lie on the injury from t = 0
)
STEPS = 240


def tolerances(scene, n):
    eps = np.finfo(float).eps
    terms = np.pi * (scene.cutoff / scene.numerics.dx) ** 2  # neighbours within the support
    dv = n * terms * eps * scene.c0**2 * scene.fluid.delta * scene.dt / scene.numerics.h
    return {"v": dv, "x": n * scene.dt * dv, "rho": n * eps * scene.fluid.rho0, "activation": 0.0}


def cli_args(out, steps=STEPS):
    scene, _ = re_sweep(RE, **TINY)
    t_end = steps * scene.dt
    argv = ["sweep", "vessel", "--re", *map(str, RE), "--t-end", repr(t_end)]
    argv += ["--every", repr(t_end / 2), "--out", str(out), "--quiet"]
    argv += ["--length", "20e-6", "--width", "10e-6", "--injury", "5e-6", "10e-6"]
    argv += ["--dx", "2e-6", "--platelet-fraction", "0.3", "--paper-rules"]
    return [*argv, "--batched"]  # the batched program, on a CPU too (in turn: below)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    assert cli.main(cli_args(out)) == 0
    return out


def test_cli_writes_members_json_and_figure(swept):
    summary = json.loads((swept / "observables.json").read_text())
    assert [m["re"] for m in summary["members"]] == list(RE)
    for k, m in enumerate(summary["members"]):
        assert [r["step"] for r in m["observables"]] == [0, STEPS // 2, STEPS]
        with h5py.File(swept / f"member_{k:03d}" / "trajectory.h5") as f:
            assert len(f["snapshots"]) == 3
    # the inlet velocities are Re nu / W, one per member
    u = [m["params"]["inlet_velocity"] for m in summary["members"]]
    np.testing.assert_allclose(u, np.array(RE) * 1e-6 / 10e-6, rtol=1e-14)
    assert (swept / "thrombus_height.png").stat().st_size > 0


def test_members_match_runs_alone(swept):
    scene, params_b = re_sweep(RE, **TINY)
    sim = sphjax.build(scene)  # one compiled simulation, run once per member
    tol = tolerances(scene, STEPS)
    summary = json.loads((swept / "observables.json").read_text())
    adhered = 0
    for k in range(len(RE)):
        params = jax.tree.map(jnp.asarray, member(params_b, k))
        # its own rebuild schedule (no refresh at the middle output): a round-off effect
        alone = sim.advance(sim.init(params), params, STEPS).state
        swept_state = io.last_state(swept / f"member_{k:03d}")
        assert int(swept_state.step) == STEPS
        for name, limit in tol.items():
            diff = np.max(np.abs(np.asarray(getattr(alone, name)) - getattr(swept_state, name)))
            assert diff <= limit, (k, name, diff, limit)
        last = summary["members"][k]["observables"][-1]
        mine = observe(sim, alone, member_params(params_b, k))
        for name in ("height", "robust_height", "footprint", "instant_height"):  # positions
            assert abs(last.pop(name) - mine.pop(name)) <= tol["x"], name
        assert last == mine  # counts of adhered, activated, thrombus and emboli
        adhered += mine["adhered"]
    assert adhered > 0  # the platelet springs took part in the comparison


@pytest.fixture(scope="module")
def smooth_batch():
    """Two Re with smoothed springs (differentiable), batched on one device."""
    scene, params_b = re_sweep(RE[:2], **{**TINY, "smoothing": 0.3e-6})
    bat = batched(scene, devices=jax.devices()[:1])
    return bat, params_b, bat.init(params_b)


def test_rebuild_decision_stays_a_cond_for_the_batch(smooth_batch):
    """vmap of the plain step turns each rebuild cond into a select (rebuild every step);
    the batched step keeps one cond per pair list."""
    bat, params_b, carry = smooth_batch

    def top_conds(fn):
        jaxpr = jax.make_jaxpr(fn)(carry, params_b).jaxpr
        inner = [e for e in jaxpr.eqns if e.primitive.name == "pjit"]
        eqns = jaxpr.eqns + [e for p in inner for e in p.params["jaxpr"].jaxpr.eqns]
        return sum(e.primitive.name == "cond" for e in eqns)

    assert top_conds(jax.vmap(bat.sim.parts.step)) == 0
    assert top_conds(bat.step) == 2  # fluid pairs and platelet pairs


def test_bad_batches_are_refused():
    scene, params_b = re_sweep(RE, **TINY)
    with pytest.raises(ValueError, match="leading member axis"):
        check(scene, scene.params)
    too_fast = params_b._replace(inlet_velocity=params_b.inlet_velocity * 2)
    with pytest.raises(SceneError, match="member 2: a speed of"):
        check(scene, too_fast)
    far = params_b._replace(d_ag=params_b.d_ag.at[1].set(5e-6))
    with pytest.raises(SceneError, match="member 1: d_ad, d_ag"):
        check(scene, far)
    stiff = params_b._replace(K_ag=params_b.K_ag.at[0].set(1e12))
    with pytest.raises(SceneError, match="member 0: .*spring"):
        check(scene, stiff)
    # within every limit at the scene's c0, but its springs' tension needs a larger c0
    louder = params_b._replace(K_ad=params_b.K_ad.at[1].multiply(1.5))
    with pytest.raises(SceneError, match="member 1: the springs .* need c0"):
        check(scene, louder)


SHARDED = textwrap.dedent(
    """
    import json, sys
    import jax, numpy as np
    from sphjax.running.sweep import re_sweep, sweep
    assert len(jax.devices()) == 2, jax.devices()
    scene, params = re_sweep((0.01, 0.02, 0.03), **json.loads(sys.argv[1]))
    t_end = int(sys.argv[2]) * scene.dt
    one = sweep(scene, params, t_end, progress=False, devices=jax.devices()[:1], batch=True)
    two = sweep(scene, params, t_end, progress=False, batch=True)
    assert two.batched.mesh.size == 2 and one.batched.mesh is None
    diff = {f: float(np.max(np.abs(getattr(one.carry.state, f) - getattr(two.carry.state, f))))
            for f in ("x", "v", "rho", "activation")}
    print(json.dumps({"diff": diff, "same_obs": one.observables == two.observables}))
    """
)


@pytest.mark.slow  # two batched programs compiled in a fresh process: ~140 s on a loaded CPU
def test_sharded_over_two_devices_equals_unsharded():
    """A batch of 3 over 2 host devices (padded to 4) against the same batch on one device."""
    steps = 120
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1])
    proc = subprocess.run(
        [sys.executable, "-c", SHARDED, json.dumps(TINY), str(steps)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    scene, _ = re_sweep(RE, **TINY)
    for name, limit in tolerances(scene, steps).items():
        assert result["diff"][name] <= limit, (name, result["diff"][name], limit)
    assert result["same_obs"]


@pytest.mark.slow  # three reverse-mode programs to compile: ~140 s on a loaded CPU
def test_grad_of_summed_batch_loss_is_sum_of_member_grads(smooth_batch):
    """One K_ad shared by all Re: d/dK sum_k L_k from the batch equals sum_k dL_k/dK from
    each member alone (the fit of one parameter against several flow rates)."""
    steps, tau = 30, 0.5e-6  # the thrombus from a platelet's first link (persist 0)
    bat, params_b, carry_b = smooth_batch
    sim, scene = bat.sim, bat.sim.scene
    run_b = batched_rollout(bat, steps)

    def batch_loss(k_ad):
        pb = params_b._replace(K_ad=jnp.broadcast_to(k_ad, params_b.K_ad.shape))
        final = run_b(carry_b, pb)
        heights = jax.vmap(lambda s, p: differentiable(s, sim.layout, p, 0.0, tau)["height"])(
            final.state, pb
        )
        return jnp.sum(heights)

    def member_loss(k_ad, k):
        p = member(params_b, k)._replace(K_ad=k_ad)
        c = sim.init(member(params_b, k))
        final = jax.lax.scan(lambda c, _: (sim.parts.step(c, p), None), c, None, steps)[0]
        return differentiable(final.state, sim.layout, p, 0.0, tau)["height"]

    k0 = jnp.asarray(float(scene.params.K_ad))
    g_batch = jax.grad(batch_loss)(k0)
    g_members = [jax.grad(member_loss)(k0, k) for k in range(2)]
    assert all(abs(float(g)) > 0 for g in g_members)
    # round-off of two evaluations of the same derivative (see the module docstring)
    np.testing.assert_allclose(float(g_batch), float(sum(g_members)), rtol=1e-9)


def test_seeds_are_a_batch_axis(tmp_path):
    # the model's own rules (open supply, quiet start): a seed keys the placement and the
    # inflow's draws; each member of the ensemble equals its seed's run alone
    kw = {k: v for k, v in TINY.items() if k != "paper_rules"}
    scene, params_b = re_sweep((0.03,), **kw)
    seeds = [0, 7]
    t_end = STEPS * scene.dt
    result = sweep(scene, params_b, t_end, out=tmp_path, seeds=seeds, progress=False, batch=True)
    assert result.seeds == seeds and result.size == 2 and result.path == "batched"
    sim = sphjax.build(scene)
    params = jax.tree.map(jnp.asarray, member(params_b, 0))
    tol = tolerances(scene, STEPS)
    placed = []
    for k, seed in enumerate(seeds):
        start = sim.initial_state(params, seed=seed)
        placed.append(np.asarray(start.platelet))
        alone = sim.advance(sim.init(params, start), params, STEPS).state
        state = result.state(k)
        assert int(state.seed) == seed
        for name, limit in tol.items():
            diff = np.max(np.abs(np.asarray(getattr(alone, name)) - getattr(state, name)))
            assert diff <= limit, (seed, name, diff, limit)
        assert np.array_equal(np.asarray(alone.platelet), np.asarray(state.platelet))
        stored = sphjax.running.config.load(tmp_path / f"member_{k:03d}" / "scene.toml")
        assert stored.platelets.seed == seed  # the member's directory can be rerun alone
    # the same density, different particles
    assert placed[0].sum() > 0 and placed[1].sum() > 0 and not np.array_equal(*placed)
    stats = sphjax.analysis.ensemble.summary([tmp_path / f"member_{k:03d}" for k in range(2)])
    assert len(stats["groups"]) == 1 and len(stats["groups"][0]["members"]) == 2
    assert "first_separation" in stats["groups"][0]  # every member wrote its event log


@pytest.mark.slow  # the batch of seeds is tested above; this is the command line around it
def test_cli_ensemble_of_seeds(tmp_path):
    argv = cli_args(tmp_path / "s", steps=40)
    argv[argv.index("--re") + 1 : argv.index("--t-end")] = ["0.01", "0.03"]
    assert cli.main([*argv, "--seeds", "2"]) == 0
    summary = json.loads((tmp_path / "s" / "observables.json").read_text())
    assert [(m["re"], m["seed"]) for m in summary["members"]] == [
        (0.01, 0),
        (0.01, 1),
        (0.03, 0),
        (0.03, 1),
    ]
    groups = summary["ensemble"]["groups"]
    assert [g["key"] for g in groups] == [0.01, 0.03]
    assert all(len(g["members"]) == 2 for g in groups)
    assert (tmp_path / "s" / "ensemble.png").stat().st_size > 0
    # pooled again from the run directories, as a user would from runs of other days
    members = [str(tmp_path / "s" / f"member_{k:03d}") for k in range(4)]
    assert cli.main(["ensemble", *members, "--out", str(tmp_path / "e.json")]) == 0
    pooled = json.loads((tmp_path / "e.json").read_text())
    assert pooled["groups"][1]["observables"] == groups[1]["observables"]


def test_on_a_cpu_the_members_run_in_turn_each_as_its_run_alone(tmp_path, capsys, monkeypatch):
    """On a CPU, where a batch is slower than its members in turn, a sweep says so and
    runs them in turn on one compiled program: each member's directory holds, bit for
    bit, what ``sphjax.simulate`` writes for that member's scene alone."""
    assert jax.default_backend() == "cpu"
    kw = {k: v for k, v in TINY.items() if k != "paper_rules"}
    scene, params_b = re_sweep((0.01, 0.03), **kw)
    t_end, every = 80 * scene.dt, 40 * scene.dt
    result = sweep(scene, params_b, t_end, every, out=tmp_path / "s", seeds=[7])
    assert result.path == "in turn" and "members in turn" in capsys.readouterr().err
    assert result.seeds == [7, 7]  # the members differ in Re, and their seed is not the scene's
    for k, seed in enumerate(result.seeds):
        params = member_params(params_b, k)
        alone = sphjax.simulate(
            sweep_seeded(scene, seed), t_end, tmp_path / f"alone{k}", every, params, progress=False
        )
        mine = tmp_path / "s" / f"member_{k:03d}"
        assert json.loads((mine / "observables.json").read_text()) == alone.observables
        for snap in io.snapshot_files(alone.out):
            a, b = io.read_state(snap), io.read_state(mine / "snapshots" / snap.name)
            for name in a._fields:
                if getattr(a, name) is not None:
                    assert np.array_equal(getattr(a, name), getattr(b, name)), (k, name)
        assert np.array_equal(result.state(k).x, alone.state.x)
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert batching() and not batching(False)  # batched where vmap batches for real
