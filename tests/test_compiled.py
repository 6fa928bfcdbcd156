"""The compiled step holds only the terms its scene uses.

A scene without platelets compiles no platelet pass, one without walls no wall terms, a
periodic one no inflow code. Checked on the step's jaxpr: the named scopes of those terms
(``platelet_pass``, ``platelet_pairs``, ``walls``, ``inflow``) and the one primitive only
the platelet pass uses (``scatter-max``, the activation update; in the compiled backend
the call of its kernel) are absent; the positive controls show the same check does see
them when the scene has them.
"""

import jax
import jax.extend
import jax.numpy as jnp
import pytest

from sphjax import build, scenes
from sphjax.numerics import native
from sphjax.numerics.integrate import Carry


def primitives_and_scopes(scene):
    """All primitive names and name-stack scopes in the jaxpr of one step (sub-jaxprs too)."""
    sim = build(scene)
    params = sim.params()
    state = sim.initial_state(params)
    carry = Carry(state, *sim.allocate(state), jnp.asarray(False))  # traced, not compiled
    jaxpr = jax.make_jaxpr(sim.parts.step)(carry, params).jaxpr
    prims, scopes = [], set()

    def walk(jp):
        for eqn in jp.eqns:
            prims.append(eqn.params.get("target_name", eqn.primitive.name))
            scopes.update(str(eqn.source_info.name_stack).split("/"))
            for sub in jax.extend.core.jaxprs_in_params(eqn.params):
                walk(sub)

    walk(jaxpr)
    return prims, scopes


@pytest.fixture(scope="module")
def poiseuille():
    return primitives_and_scopes(scenes.poiseuille(10))


def test_poiseuille_step_has_no_platelet_or_inflow_code(poiseuille):
    prims, scopes = poiseuille
    assert "scatter-max" not in prims
    assert not {"platelet_pass", "platelet_pairs", "inflow"} & scopes
    assert "walls" in scopes  # it has walls


def test_periodic_box_has_no_wall_terms():
    prims, scopes = primitives_and_scopes(scenes.taylor_green(10))
    assert not {"walls", "inflow", "platelet_pass"} & scopes


@pytest.mark.parametrize("backend", [pytest.param("xla", marks=pytest.mark.slow), "native"])
def test_vessel_compiles_the_platelet_pass_only_with_platelets(backend):
    if backend == "native" and not native.available():
        pytest.skip("no C++ compiler here")
    with_p = primitives_and_scopes(scenes.vessel(dx=2e-6, dt=None, pair_backend=backend))
    without = primitives_and_scopes(
        scenes.vessel(dx=2e-6, dt=None, platelet_density=None, pair_backend=backend)
    )
    assert {"platelet_pass", "platelet_pairs", "inflow", "walls"} <= with_p[1]
    assert "inflow" in without[1] and not {"platelet_pass", "platelet_pairs"} & without[1]
    if backend == "native":  # the springs are one call of their kernel
        assert native.SPRINGS in with_p[0] and native.SPRINGS not in without[0]
        return
    assert "scatter-max" in with_p[0]
    assert "scatter-max" not in without[0]
    n_scatter = lambda prims: sum(p.startswith("scatter") for p in prims)  # noqa: E731
    assert n_scatter(without[0]) < n_scatter(with_p[0])
