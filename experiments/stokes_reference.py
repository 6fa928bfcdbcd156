"""The drag on a square held on the wall of a Couette channel, from a resolved Stokes solve.

The reference for the ``hold`` check of ``experiments/platelet_body.py``: the same
channel (periodic length L, width W, the upper plate at gamma W), a square of side a on
the lower wall at mid-length, and the creeping-flow equations

    -mu lap u + grad p = 0,    div u = 0

on a staggered (marker-and-cell) grid of spacing h (Harlow & Welch 1965): u on the cells'
vertical faces, v on their horizontal faces, p at their centres; no slip on the plates
and on the square's faces (a ghost value -u across a solid face half a cell away), one
pressure pinned. The steady force on the square is the momentum the upper plate puts in
less what the open lower wall takes out,

    F = mu int_top du/dy dx - mu int_bottom du/dy dx,

since the flow is periodic and nothing else acts on it. ``drag`` gives F / (tau_w a),
tau_w = mu gamma.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


def _solid(nx: int, ny: int, h: float, length: float, a: float) -> np.ndarray:
    """(nx, ny) the cells whose centre lies in the square on the lower wall at mid-length."""
    xc, yc = (np.arange(nx) + 0.5) * h, (np.arange(ny) + 0.5) * h
    x0 = 0.5 * (length - a)
    return (xc[:, None] > x0) & (xc[:, None] < x0 + a) & (yc[None, :] < a)


def _system(solid: np.ndarray, h: float, mu: float, top: float):
    """The sparse system (A, b) of the staggered Stokes equations and the u block's size."""
    nx, ny = solid.shape
    n_u, n_v = nx * ny, nx * (ny - 1)
    iu = lambda i, j: (i % nx) * ny + j  # noqa: E731 u at x = i h, y = (j + 1/2) h
    iv = lambda i, j: n_u + (i % nx) * (ny - 1) + j - 1  # noqa: E731 v at y = j h, 1 <= j < ny
    ip = lambda i, j: n_u + n_v + (i % nx) * ny + j  # noqa: E731 p at the cell centre
    rows, cols, vals = [], [], []
    b = np.zeros(n_u + n_v + nx * ny)
    c = mu / h**2

    def put(r, col, v):
        rows.append(r)
        cols.append(col)
        vals.append(v)

    for i in range(nx):
        for j in range(ny):
            r = iu(i, j)
            if solid[i, j] or solid[i - 1, j]:  # a face of or inside the square
                put(r, r, 1.0)
                continue
            diag = 4 * c
            put(r, iu(i + 1, j), -c)
            put(r, iu(i - 1, j), -c)
            for jj in (j - 1, j + 1):
                if jj >= ny:  # the upper plate: ghost 2 U - u
                    diag += c
                    b[r] += 2 * c * top
                elif jj < 0 or solid[i, jj] or solid[i - 1, jj]:  # a wall at rest: ghost -u
                    diag += c
                else:
                    put(r, iu(i, jj), -c)
            put(r, r, diag)
            put(r, ip(i, j), 1 / h)
            put(r, ip(i - 1, j), -1 / h)
    for i in range(nx):
        for j in range(1, ny):
            r = iv(i, j)
            if solid[i, j] or solid[i, j - 1]:
                put(r, r, 1.0)
                continue
            diag = 4 * c
            for jj in (j - 1, j + 1):  # v = 0 on a plate or the square's face: no term
                if 1 <= jj <= ny - 1 and not (solid[i, jj] or solid[i, jj - 1]):
                    put(r, iv(i, jj), -c)
            for ii in ((i - 1) % nx, (i + 1) % nx):
                if solid[ii, j] or solid[ii, j - 1]:  # the square's side: ghost -v
                    diag += c
                else:
                    put(r, iv(ii, j), -c)
            put(r, r, diag)
            put(r, ip(i, j), 1 / h)
            put(r, ip(i, j - 1), -1 / h)
    for i in range(nx):
        for j in range(ny):
            r = ip(i, j)
            if solid[i, j] or (i, j) == (0, ny - 1):  # inside the square, or the pinned one
                put(r, r, 1.0)
                continue
            put(r, iu(i + 1, j), 1 / h)
            put(r, iu(i, j), -1 / h)
            if j + 1 < ny:
                put(r, iv(i, j + 1), 1 / h)
            if j >= 1:
                put(r, iv(i, j), -1 / h)
    return sp.csc_matrix((vals, (rows, cols)), shape=(len(b),) * 2), b, n_u


def drag(
    h: float,
    length: float = 20e-6,
    width: float = 20e-6,
    a: float = 2e-6,
    gamma: float = 500.0,
    mu: float = 1e-3,
) -> float:
    """F / (tau_w a) on the square at grid spacing h (module docstring)."""
    nx, ny = round(length / h), round(width / h)
    solid = _solid(nx, ny, h, length, a)
    top = gamma * width
    A, b, n_u = _system(solid, h, mu, top)
    u = spla.spsolve(A, b)[:n_u].reshape(nx, ny)
    centre = 0.5 * (u + np.roll(u, -1, 0))  # u at the cell centres
    put_in = mu * np.sum(top - centre[:, -1]) / (0.5 * h) * h
    taken = mu * np.sum(centre[~solid[:, 0], 0]) / (0.5 * h) * h
    return float((put_in - taken) / (mu * gamma * a))
