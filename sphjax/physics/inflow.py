"""Uniform-velocity inlet and zero-pressure outlet with a fixed particle count.

The vessel is flanked by two buffers one kernel support deep (Federico et al. 2012;
Tafuni et al. 2018), and beyond the outlet buffer lies a park of reserve particles:

- inlet buffer particles move along x with the inlet profile u(y) of mean U (``profile``)
  and take the pressure extrapolated from the fluid; one that crosses the inlet plane
  becomes fluid, and the lattice slot it leaves (one buffer depth upstream) is refilled
  from the park. Each row of the buffer moves at one speed, so it stays a full row;
- a fluid particle that crosses the outlet plane joins the outlet buffer, where p = 0; it
  keeps the streamwise velocity it crossed with (zero gradient along the flow), so a
  developed profile leaves row by row as it came in, and takes the transverse velocity
  of the fluid and outlet particles around it (kernel average), so that the buffer
  follows a disturbed flow across and leaves no hole. (Both components frozen left holes
  that a thrombus's wake opened and that stopped a run; both averaged made the near-wall
  outlet particles slip, faster than the fluid they replace.);
- an outlet particle that leaves the buffer is parked: zero mass in every sum, frozen.

The park is far from the inlet, so nothing interacts across the outlet/inlet seam; the
buffer lattice is always full, so inflowing particles never overlap; every particle keeps
its index and re-enters non-activated. With an open platelet supply a particle that
re-enters is a platelet by a fresh draw (``draws``, keyed on the run's seed, the particle
and the step), so the inflow carries the scene's platelet density whatever the thrombus
holds; with the paper's closed supply it keeps its platelet identity.
If the park runs dry the step raises the ``starved`` flag (the runner stops with advice).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp

from sphjax.state import FLUID, INLET, OUTLET, RESERVE

Array = jnp.ndarray


def profile(shape: str, y_lo: float, y_hi: float) -> Callable[[Array, Array], Array]:
    """``speed(y, u)``: the inlet velocity at heights y for a mean velocity u.

    ``"poiseuille"``: 6 u s (1 - s), s = (y - y_lo) / (y_hi - y_lo), the developed plane
    Poiseuille profile; ``"uniform"``: u (a plug).
    """

    def poiseuille(y, u):
        s = (y - y_lo) / (y_hi - y_lo)
        return 6.0 * u * s * (1.0 - s)

    def uniform(y, u):
        return jnp.broadcast_to(u, y.shape).astype(y.dtype)

    return {"poiseuille": poiseuille, "uniform": uniform}[shape]


class Recycled(NamedTuple):
    x: Array
    v: Array
    rho: Array
    kind: Array
    activation: Array
    platelet: Array
    starved: Array  # () bool


def recycle(
    x, v, rho, kind, activation, platelet, x_in, x_out, depth, u_in, rho0, draw=None
) -> Recycled:
    """Apply the kind transitions of one step (after the drift).

    ``u_in`` (N,) is the inlet speed at each particle's height: a refilled slot takes the
    speed of the particle that entered from its row. ``draw`` (N,) bool, for an open
    supply: whether each particle, if it is refilled into the inlet now, is a platelet
    (None: platelets keep their identity).
    """
    n = x.shape[0]
    enter = (kind == INLET) & (x[:, 0] >= x_in)
    to_outlet = (kind == FLUID) & (x[:, 0] >= x_out)
    leave = (kind == OUTLET) & (x[:, 0] >= x_out + depth)
    kind = jnp.where(enter, FLUID, kind)
    kind = jnp.where(to_outlet, OUTLET, kind)
    kind = jnp.where(leave, RESERVE, kind)
    activation = jnp.where(leave, 0.0, activation)
    v = jnp.where(leave[:, None], 0.0, v)
    rho = jnp.where(leave, rho0, rho)
    # the k-th entering particle's slot is refilled by the k-th parked particle
    parked = kind == RESERVE
    n_enter = jnp.sum(enter)
    starved = n_enter > jnp.sum(parked)
    order = jnp.cumsum(enter) - 1
    donors = jnp.nonzero(parked, size=n, fill_value=n)[0]
    target = jnp.where(enter, donors[jnp.clip(order, 0, n - 1)], n)
    slot = x - jnp.array([depth, 0.0], x.dtype)
    x = x.at[target].set(slot, mode="drop")
    v = v.at[target].set(jnp.stack([u_in, 0.0 * u_in], -1).astype(v.dtype), mode="drop")
    rho = rho.at[target].set(rho0, mode="drop")
    kind = kind.at[target].set(INLET, mode="drop")
    activation = activation.at[target].set(0.0, mode="drop")
    if draw is not None:
        platelet = jnp.where(leave, False, platelet)
        platelet = platelet.at[target].set(draw.at[target].get(mode="fill", fill_value=False))
    return Recycled(x, v, rho, kind, activation, platelet, starved)
