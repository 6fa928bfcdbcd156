"""The lumen: the channel between the walls, straight or narrowed by a smooth constriction.

A constriction (``Geometry.constriction`` = (severity s, centre x_c, length l[, eccentricity
e]), x_c measured from the inlet like the injury) narrows the walls by a raised cosine, the
shape of the idealised stenoses of the literature (e.g. Young & Tsai 1973; Ku 1997):

    y_lo(x) = Y_lo + (1 + e) (s W / 2) b(x),    y_hi(x) = Y_hi - (1 - e) (s W / 2) b(x),
    b(x) = (1 + cos(2 pi (x - x_c) / l)) / 2   for |x - x_c| < l / 2, else 0,

so the width h(x) = W (1 - s b(x)) falls to W (1 - s) at the throat x_c (s = 0.5: a 50 %
stenosis by diameter), and each wall is continuous with its slope. With l the period of a
periodic channel and x_c its middle, b is smooth everywhere. The eccentricity e in [-1, 1]
shares the narrowing between the walls: e = 0 narrows both alike (the default), e = 1 the
lower wall alone (a plaque on the injured side, the throat's centreline s W / 2 above the
channel's), e = -1 the upper alone. The width, and with it lubrication theory's flow rate
and pressure drop, does not depend on e.

A particle's distance to a wall is its distance to the wall's tangent at the particle's
abscissa, and the normal is that tangent's, pointing into the lumen:

    d_lo = (y - y_lo(x)) / sqrt(1 + y_lo'(x)^2),    n_lo = (-y_lo'(x), 1) / sqrt(1 + y_lo'(x)^2)

(and alike for the upper wall, n_hi = (y_hi'(x), -1) / sqrt(1 + y_hi'(x)^2)). On a straight
piece it is exact. On a curve it is off by about kappa (d sin theta)^2 / 2, kappa the
curvature and theta the slope angle, and the two peak at different places (kappa at the
throat, theta on the flanks): for the severest vessel here (s = 0.5, l = 30 um, W = 20 um)
the error is 0.005 um at d = 1 um, 0.075 um at 4 um and 0.29 um at 8 um (measured against
the nearest point of the curve). A straight lumen (no constriction) takes the flat walls'
formulas d_lo = y - Y_lo, d_hi = Y_hi - y, unchanged to the bit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

Array = jnp.ndarray


class Lumen(NamedTuple):
    """The walls' surfaces: flat at y = y_lo and y = y_hi, narrowed where ``severity`` > 0
    over ``length`` around ``centre`` (absolute x, not from the inlet), shared between the
    walls by ``eccentricity`` (module docstring)."""

    y_lo: float
    y_hi: float
    severity: float = 0.0
    centre: float = 0.0
    length: float = 1.0
    eccentricity: float = 0.0

    @property
    def straight(self) -> bool:
        return self.severity == 0.0

    def bump(self, x, xp=jnp):
        """(b(x), b'(x)): the raised cosine and its slope (module docstring)."""
        phase = 2 * math.pi * (x - self.centre) / self.length
        inside = xp.abs(x - self.centre) < 0.5 * self.length
        b = xp.where(inside, 0.5 * (1 + xp.cos(phase)), 0.0)
        slope = xp.where(inside, -math.pi / self.length * xp.sin(phase), 0.0)
        return b, slope

    def walls(self, x, xp=jnp):
        """(y_lo(x), y_hi(x), y_lo'(x), y_hi'(x)): the surfaces over abscissae ``x`` and
        their slopes."""
        b, slope = self.bump(x, xp)
        width = self.y_hi - self.y_lo
        lower = 0.5 * (1 + self.eccentricity) * self.severity * width
        upper = 0.5 * (1 - self.eccentricity) * self.severity * width
        return self.y_lo + lower * b, self.y_hi - upper * b, lower * slope, -upper * slope

    def surfaces(self, x: Array, xp=jnp):
        """(d_lo, n_lo, d_hi, n_hi): each point's signed distance to the lower and upper
        surface (positive inside the lumen) and the surfaces' unit normals into the lumen."""
        lo, hi, slope_lo, slope_hi = self.walls(x[:, 0], xp)
        norm_lo = xp.sqrt(1 + slope_lo**2)
        # mirror walls share one norm (two, XLA may fuse differently: a round-off change)
        norm_hi = norm_lo if self.eccentricity == 0 else xp.sqrt(1 + slope_hi**2)
        n_lo = xp.stack([-slope_lo, xp.ones_like(slope_lo)], -1) / norm_lo[:, None]
        n_hi = xp.stack([slope_hi, -xp.ones_like(slope_hi)], -1) / norm_hi[:, None]
        return (x[:, 1] - lo) / norm_lo, n_lo, (hi - x[:, 1]) / norm_hi, n_hi

    def clearance(self, x: Array, xp=jnp) -> Array:
        """(N,) signed distance to the nearer wall surface, negative inside a wall."""
        if self.straight:
            y = x[:, 1]
            return xp.minimum(y - self.y_lo, self.y_hi - y)
        d_lo, _, d_hi, _ = self.surfaces(x, xp)
        return xp.minimum(d_lo, d_hi)

    def height(self, x: Array, xp=jnp) -> Array:
        """(N,) distance above the lower wall's surface (y - y_lo where it is straight)."""
        if self.straight:
            return x[:, 1] - self.y_lo
        return self.surfaces(x, xp)[0]

    def to_injury(self, x: Array, span: tuple[float, float]) -> Array:
        """(N, 2) vectors from points x to their nearest points of the injured stretch
        x0 <= x <= x1 of the lower surface: the foot of the normal where it lands in the
        stretch, else the nearer end (``to_segment`` where the wall is straight)."""
        if self.straight:
            return to_segment(x, span, self.y_lo)
        d_lo, n_lo, _, _ = self.surfaces(x)
        foot = x - d_lo[:, None] * n_lo
        ends = jnp.asarray(span, x.dtype)
        end_lo = self.walls(ends)[0]
        before, after = foot[:, 0] < span[0], foot[:, 0] > span[1]
        end = jnp.where(before[:, None], jnp.stack([ends[0], end_lo[0]]), foot)
        end = jnp.where(after[:, None], jnp.stack([ends[1], end_lo[1]]), end)
        return end - x

    def width(self, x, xp=jnp):
        """h(x) = y_hi(x) - y_lo(x), the local width."""
        lo, hi, _, _ = self.walls(x, xp)
        return hi - lo


def constriction(severity: float, centre: float, length: float, eccentricity: float = 0.0):
    """``Geometry.constriction`` of these values: three numbers, a fourth only where the
    eccentricity is not 0 (so a symmetric constriction reads as it always has)."""
    return (severity, centre, length) + ((eccentricity,) if eccentricity else ())


def to_segment(x, span, y0):
    """(N, 2) vectors from points x to their nearest points of the segment span x [y0]."""
    nearest_x = jnp.clip(x[:, 0], span[0], span[1])
    return jnp.stack([nearest_x - x[:, 0], y0 - x[:, 1]], -1)


def _inverse_cube(lumen: Lumen, x0, x1: float):
    """The integral of h(x)^-3 from x0 (a number or an array; 0 from x1 on) to x1, by
    trapezoids of 1/20000 of the span."""
    x0 = np.minimum(x0, x1)
    xs = np.linspace(np.min(x0), x1, 20001)
    f = lumen.width(xs, np) ** -3.0
    upto = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(xs))])
    return upto[-1] - np.interp(x0, xs, upto)


def pressure_drop(lumen: Lumen, nu: float, flux: float, x0, x1: float):
    """Kinematic pressure drop (p / rho, m^2/s^2) from x0 (a number or an array) to x1 of a
    Stokes flow of rate ``flux`` per unit depth (m^2/s) in the lubrication limit (Reynolds
    1886): each section carries Q = -(h^3 / 12 mu) dp/dx, so p(x0) - p(x1) = 12 nu Q
    integral of h^-3 dx. Its error is O((W / l)^2) relative, l the length over which h
    changes."""
    return 12.0 * nu * flux * _inverse_cube(lumen, x0, x1)


def lubrication_flux(lumen: Lumen, body_force: float, nu: float, x0: float, x1: float) -> float:
    """Flow rate per unit depth (m^2/s) driven by the body force F along a periodic channel
    x0..x1 in the lubrication limit: the pressure returns to its value over a period, so the
    force's work F (x1 - x0) meets the drop of ``pressure_drop``,

        Q = F (x1 - x0) / (12 nu integral of h^-3 dx),

    which is Q = F W^3 / (12 nu) in a straight channel (plane Poiseuille)."""
    return body_force * (x1 - x0) / (12.0 * nu * _inverse_cube(lumen, x0, x1))


def periodic_pressure(lumen: Lumen, body_force: float, nu: float, x0: float, x1: float, x):
    """Kinematic pressure p(x) - p(x0) of that flow (``lubrication_flux``) at abscissae x0 <=
    x <= x1: the body force gains F (x - x0), the sections lose 12 nu Q integral of h^-3."""
    flux = lubrication_flux(lumen, body_force, nu, x0, x1)
    lost = pressure_drop(lumen, nu, flux, x0, x1) - pressure_drop(lumen, nu, flux, x, x1)
    return body_force * (np.asarray(x) - x0) - lost
