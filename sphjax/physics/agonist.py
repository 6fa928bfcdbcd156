"""A soluble agonist (ADP) that activated platelets release and the plasma carries.

Every particle carries the agonist's concentration c (mol/m^3, ``State.agonist``). The
particles move with the flow, so the advection is exact; between them the agonist
diffuses, decays and is released:

    dc_a/dt = lambda sum_b 4 m_b D / (rho_a + rho_b) (c_a - c_b) F_ab  -  k c_a  +  s_a,
    F_ab = x_ab . grad_a W_ab / |x_ab|^2 = (1/r) dW/dr (<= 0),

the diffusion in the conservative form of Cleary & Monaghan (1999) (Brookshaw's 1985
Laplacian, 2 sum_b V_b (c_a - c_b) F_ab, at uniform density), D = ``Params.diffusivity``,
k = ``Params.decay``. lambda = -d / sum_b V_b |x_ab|^2 F_ab, the sum over a full
lattice of spacing dx (``lattice_norm``), makes the Laplacian exact for a quadratic on
the lattice: the discrete second moment differs from its integral, -d, by a fixed
fraction at fixed h / dx (+1.05 % for the cubic spline at h = 1.3 dx, -0.08 % for
Wendland C2 at 2 dx), which no refinement removes; normalised, the error falls as h^2
(``experiments/agonist.py``). It is one number for the run, so the exchange stays
conservative and a wall's truncated support is not renormalised. A particle stands for the volume V = dx^2 z of the vessel, z the
slab's depth (``Platelets.depth``), and holds the amount n_a = c_a V; each pair's exchange
is antisymmetric in a and b, so the diffusion keeps sum_a n_a to round-off.

The source s_a: an activated platelet releases ``Params.release_rate`` r (mol/s) while it
is activated (r a dt in a step, a its activation) and the dose ``Params.release_dose`` Q
(mol) as it becomes activated: Q times the rise of its activation above the largest it
has released for (``State.dosed``; Q once under the hard rules, spread over the taper
with ``smoothing``; a platelet activated at t = 0 releases at the first step, and a
particle that leaves the fluid forgets its dose). A body's release (``bodies``:
its anchor carries the platelet) is shared equally by its k^2 members; a pending anchor
keeps its own.

Boundaries: the diffusion acts between fluid particles only, so the walls hold no flux
(the truncated sums are conservative); particles enter through the inlet with c = 0 (the
diffusion across the inlet plane is left out: at the vessel's Peclet number U W / D ~ 40,
Re 0.01, it reaches D / U ~ 0.5 um upstream); a particle that reaches the outlet takes its
agonist with it and keeps it, frozen, through the outlet buffer (no diffusive flux across
the outlet plane, the usual outflow condition); a parked particle is emptied.

``State.budget`` counts, since t = 0, the amounts released, decayed and carried out, so
that released - decayed - out = held, the sum of c V over the fluid, to round-off.

In a step, after its pass (``integrate``): one explicit Euler step of the diffusion at the
new positions (stable for dt <= 0.125 h^2 / D, ``scene.limits``), the decay exactly,
c <- c exp(-k dt), then the release. The diffusion's pair sum is taken here in JAX over
the fluid pair list, not in the compiled pair pass (``fluid``).

Activation by the agonist (``Platelets.activation = "agonist"``): a platelet sees the mean
c over its body's members (its own c where it is one particle) and is triggered where that
exceeds ``Params.c_act`` (over a taper of width ``Params.c_width`` above it, so that c_act
can be fitted by gradient: ``trigger``); it, or the injury's contact, must be held for
``Params.tau_act`` (``hold``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sphjax.numerics import neighbors
from sphjax.numerics.lattice import Layout
from sphjax.physics import kernels
from sphjax.physics.platelets import ACTIVE, taper
from sphjax.state import FLUID, OUTLET, Params, State

Array = jnp.ndarray


class AgonistFns(NamedTuple):
    """The agonist's operations for a scene (``agonist_fns``)."""

    advance: Callable[[State, State, neighbors.Pairs, Params], State]  # (before, after, ...)
    trigger: Callable[[State, Params], Array] | None  # the agonist rule's trigger, or None


def _get(values: Array, index: Array, fill) -> Array:
    return values.at[index].get(mode="fill", fill_value=fill)


def lattice_norm(kernel: kernels.Kernel, h: float, dx: float, dim: int = 2) -> float:
    """lambda = -d / sum_b V_b |x_ab|^2 F_ab over the square lattice of spacing dx within
    the kernel's support (module docstring)."""
    reach = int(np.ceil(kernel.support * h / dx))
    axis = np.arange(-reach, reach + 1) * dx
    r2 = sum(a**2 for a in np.meshgrid(*[axis] * dim)).ravel()
    r2 = r2[r2 > 0]
    moment = dx**dim * float(np.sum(r2 * np.asarray(kernel.f(jnp.asarray(r2), h))))
    return -dim / moment


def diffusion(
    kernel: kernels.Kernel, h: float, m: float, norm: float, period: Array, periodic
) -> Callable:
    """``rates(c, x, rho, carrier, i, j, D) -> dc/dt``: the conservative SPH Laplacian
    (module docstring; ``norm`` its lambda) over the pairs (i, j) (each once, padded with
    N) whose two ends are ``carrier``s; ``period`` the box along the periodic axes (any
    nonzero value elsewhere)."""

    def rates(c, x, rho, carrier, i, j, D):
        live = _get(carrier, i, False) & _get(carrier, j, False)
        dr = neighbors.wrap(_get(x, i, 0.0) - _get(x, j, 0.0), period, periodic)
        f = kernel.f(jnp.sum(dr**2, -1), h)
        weight = 4.0 * norm * m * D / (_get(rho, i, 1.0) + _get(rho, j, 1.0)) * f
        flux = jnp.where(live, weight * (_get(c, i, 0.0) - _get(c, j, 0.0)), 0.0)
        return jnp.zeros_like(c).at[i].add(flux, mode="drop").at[j].add(-flux, mode="drop")

    return rates


def _seen(state: State, size: int) -> Array:
    """(N,) the mean c over each body's members at its anchor, a particle's own c elsewhere
    (one-particle platelets, pending anchors, plasma)."""
    c, body = state.agonist, state.body
    if body is None:
        return c
    n = c.shape[0]
    mean = jax.ops.segment_sum(c, body, num_segments=n + 1)[:n] / size
    return jnp.where(body == jnp.arange(n), mean, c)


def _deposit(amount: Array, body: Array | None, size: int) -> Array:
    """(N,) the amounts released at the platelets (anchors) shared by their bodies'
    members: amount / k^2 at each member, a pending anchor's at itself."""
    if body is None:
        return amount
    n = amount.shape[0]
    return jnp.where(body < n, _get(amount, body, 0.0) / size, amount)


def trigger(state: State, params: Params, size: int) -> Array:
    """(N,) the agonist rule's trigger at the live platelets, 1 - phi(c) with phi the
    taper of ``platelets.taper`` from c_act + w down to c_act, w = ``Params.c_width``: 0 up
    to c_act, 1 from c_act + w on, smooth between; w = 0 gives the hard c > c_act."""
    live = state.platelet & (state.kind == FLUID)
    seen = _seen(state, size)
    on = 1.0 - taper(seen, params.c_act + params.c_width, params.c_width)
    return jnp.where(live, on, 0.0).astype(state.rho.dtype)


def hold(state: State, triggered: Array, params: Params) -> tuple[Array, Array]:
    """(activation, contact) under the agonist rule: a trigger (``triggered`` >= ACTIVE:
    the injury's contact, the agonist, or the platelet's own activation) starts the clock
    ``State.contact``, a lapse before ``tau_act`` resets it, and the activation follows
    ``triggered`` once the trigger has been held for ``tau_act`` (at once when 0)."""
    on = triggered >= ACTIVE
    contact = jnp.where(on, jnp.where(jnp.isinf(state.contact), state.t, state.contact), jnp.inf)
    ready = (params.tau_act <= 0) | (state.t - contact >= params.tau_act)
    return jnp.where(ready, triggered, state.activation), contact


def advance(
    rates: Callable, dt: float, volume: float, size: int, before: State, s: State, pairs, params
) -> State:
    """The agonist of ``s``, the state at the end of a step from ``before``: what left the
    fluid counted out, one Euler step of the diffusion over ``pairs``, the exact decay and
    the release (module docstring); ``State.budget`` updated."""
    c, fluid = s.agonist, s.kind == FLUID
    out = volume * jnp.sum(jnp.where((before.kind == FLUID) & ~fluid, c, 0.0))
    i, j = neighbors.pair_arrays(pairs)
    c = c + dt * rates(c, s.x, s.rho, fluid, i, j, params.diffusivity)
    keep = jnp.exp(-params.decay * dt)
    decayed = volume * jnp.sum(jnp.where(fluid, c, 0.0)) * (1.0 - keep)
    c = c * keep
    activation = jnp.where(s.platelet & fluid, s.activation, 0.0)
    rise = jnp.maximum(activation - s.dosed, 0.0)
    amount = params.release_rate * dt * activation + params.release_dose * rise
    c = c + _deposit(amount, s.body, size) / volume
    c = jnp.where(fluid, c, jnp.where(s.kind == OUTLET, s.agonist, 0.0))
    budget = s.budget + jnp.stack([jnp.sum(amount), decayed, out]).astype(s.budget.dtype)
    dosed = jnp.where(s.platelet & fluid, jnp.maximum(s.dosed, activation), 0.0)
    return s._replace(agonist=c, budget=budget, dosed=dosed)


def volume(scene) -> float:
    """V = dx^2 z (m^3): the vessel's volume a particle stands for, z the slab's depth."""
    return scene.numerics.dx**2 * scene.platelets.depth


def held(state: State, volume: float) -> Array:
    """The amount of agonist in the fluid (mol): sum of c V."""
    return volume * jnp.sum(jnp.where(state.kind == FLUID, state.agonist, 0.0))


def agonist_fns(scene, lay: Layout) -> AgonistFns | None:
    """The agonist's operations for a scene that carries one (``Platelets.agonist``), else
    None (nothing of it is compiled)."""
    pl, num = scene.platelets, scene.numerics
    if pl is None or not pl.agonist:
        return None
    periodic = scene.geometry.periodic
    period = jnp.where(jnp.asarray(periodic), jnp.asarray(lay.extent, num.dtype), 1.0)
    kernel = kernels.get(num.kernel, scene.dim)
    norm = lattice_norm(kernel, num.h, num.dx, scene.dim)
    rates = diffusion(kernel, num.h, scene.particle_mass, norm, period, periodic)
    size = pl.side(num.dx) ** 2
    v = volume(scene)

    def step(before, s, pairs, params):
        return advance(rates, scene.dt, v, size, before, s, pairs, params)

    rule = None
    if pl.activation == "agonist":

        def rule(state, params):
            return trigger(state, params, size)

    return AgonistFns(step, rule)
