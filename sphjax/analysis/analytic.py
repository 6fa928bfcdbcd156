"""Analytic solutions for validation (Morris, Fox & Zhu 1997; Womersley 1955; Taylor-Green)."""

from __future__ import annotations

import numpy as np


def poiseuille(y, t, width, force, nu, terms: int = 200):
    """Start-up of plane Poiseuille flow (Morris, Fox & Zhu 1997, Eq. 21)."""
    y = np.asarray(y, float)
    u = force / (2 * nu) * y * (width - y)
    n = np.arange(terms)[:, None]
    k = (2 * n + 1) * np.pi / width
    series = 4 * force * width**2 / (nu * np.pi**3 * (2 * n + 1) ** 3) * np.sin(k * y)
    return u - np.sum(series * np.exp(-(k**2) * nu * t), axis=0)


def womersley(y, t, width, force, nu, amplitude, period):
    """Plane Womersley flow: the periodic state of a channel driven by F (1 + a sin omega t).

    Walls at y = 0 and y = W (no slip), omega = 2 pi / T. The velocity solves
    du/dt = F (1 + a sin omega t) + nu d^2u/dy^2, u(0, t) = u(W, t) = 0:

        u(y, t) = F y (W - y) / (2 nu)
                  + Im[(a F / (i omega)) (1 - cosh(k (y - W/2)) / cosh(k W/2)) e^{i omega t}],

    k = sqrt(i omega / nu); the Womersley number alpha = (W/2) sqrt(omega / nu) = |k| W / 2
    compares the width with the Stokes layer sqrt(2 nu / omega). At alpha << 1 the flow
    follows the force quasi-steadily, a Poiseuille profile times 1 + a sin omega t; at
    alpha >> 1 the core moves as a plug a F / omega a quarter period behind the force, with
    the shear confined to the Stokes layers. a = 0 or T = 0 gives steady Poiseuille flow.
    """
    y = np.asarray(y, float)
    steady = force / (2 * nu) * y * (width - y)
    if amplitude == 0 or period <= 0:
        return np.broadcast_to(steady, np.broadcast_shapes(steady.shape, np.shape(t)))
    omega = 2 * np.pi / period
    k = np.sqrt(1j * omega / nu)
    shape = 1 - np.cosh(k * (y - width / 2)) / np.cosh(k * width / 2)
    return steady + np.imag(amplitude * force / (1j * omega) * shape * np.exp(1j * omega * t))


def couette(y, t, width, velocity, nu, terms: int = 200):
    """Start-up of plane Couette flow, upper plate moving at ``velocity`` (Morris et al. 1997)."""
    y = np.asarray(y, float)
    n = np.arange(1, terms + 1)[:, None]
    k = n * np.pi / width
    series = 2 * velocity / (n * np.pi) * (-1.0) ** n * np.sin(k * y) * np.exp(-(k**2) * nu * t)
    return velocity * y / width + np.sum(series, axis=0)


def taylor_green_decay_rate(side, nu):
    """Kinetic energy of the Taylor-Green vortex decays as exp(-rate t), rate = 16 pi^2 nu / side^2."""
    return 16 * np.pi**2 * nu / side**2


def gaussian(x, t, sigma0, diffusivity, side, images: int = 2):
    """A Gaussian of peak 1 and width sigma0 at t = 0, centred in a periodic square of
    ``side``, diffusing at D: c = (sigma0 / sigma)^2 sum over the images exp(-r^2 / (2
    sigma^2)), sigma^2 = sigma0^2 + 2 D t (the images within ``images`` periods)."""
    x = np.asarray(x, float)
    var = sigma0**2 + 2.0 * diffusivity * t
    shifts = np.arange(-images, images + 1) * side
    total = np.zeros(len(x))
    for sx in shifts:
        for sy in shifts:
            r2 = (x[:, 0] - 0.5 * side - sx) ** 2 + (x[:, 1] - 0.5 * side - sy) ** 2
            total += np.exp(-r2 / (2.0 * var))
    return sigma0**2 / var * total


def l2_rel(u_sim, u_exact) -> float:
    """Relative L2 error sqrt(sum (u - u_ex)^2 / sum u_ex^2)."""
    u_sim, u_exact = np.asarray(u_sim), np.asarray(u_exact)
    return float(np.sqrt(np.sum((u_sim - u_exact) ** 2) / np.sum(u_exact**2)))
