"""The pair passes as compiled loops, and their adjoints: C++ kernels called through the XLA FFI.

XLA on a CPU runs the pair pass (``fluid.pair_pass``) as some eighty kernels: each gathered
field and each per-pair intermediate is written to memory and read back, and at small sizes
the cost of launching them dominates. ``csrc/pair_pass.cc`` does the same arithmetic in one
loop over the pairs, from the per-particle fields as they are (it forms the quotients
once per particle), adding into the sums directly; it agrees with the XLA pass to
round-off (``tests/test_native.py``).
``csrc/springs.cc`` does the same for the platelet springs (``platelets``), whose XLA form
is some fifteen small kernels over the platelet pairs, and ``csrc/pairs.cc`` finds the pair
lists with a cell list (``neighbors``), where jax-md's rebuild took ~30 ms at the vessel's
size.

It is compiled on first use with the system's C++ compiler into a cache
(``$SPHJAX_CACHE``, default ``~/.cache/sphjax``), keyed by the sources, the compiler flags,
the jax version and the CPU. Where that fails the pass stays in XLA (``available``).
The derivatives are the XLA passes' (``_with_adjoint``), so a fit differentiates exactly what
the forward run computed, to round-off. Forward mode (``jax.jvp``, ``jacfwd``) runs the XLA
forms' JVPs; reverse mode runs compiled adjoints, ``csrc/pair_adjoint.cc`` for the pair pass
and one in ``csrc/springs.cc`` for the springs, which give the cotangents XLA's vjp gives
(``tests/test_native.py``) at a fraction of its cost: on the paper's vessel a gradient over
10^4 steps costs about 5 forward runs, against 16 with XLA's vjp
(``experiments/grad_bench.py --vessel``). Their results are kept by a checkpointed step
(``KEPT``, ``gradients.nested``), so that its backward pass runs the kernels' adjoints
without running the kernels again. Under ``vmap`` the members are called one after the
other. The pairs are shared among the threads of XLA's CPU pool, at least 16,384 per thread
(the vessel at dx = 1 um: two chunks on two cores), in chunks summed into buffers of their
own and added in a fixed order, so that a machine repeats its results bit for bit (another
thread count changes them by round-off).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.ad_checkpoint import checkpoint_name
from jax.custom_derivatives import SymbolicZero

from sphjax.numerics.jax_private import batch_linear_call, jaxpr_as_fun
from sphjax.physics.kernels import NORMS

CSRC = Path(__file__).parent / "csrc"
SOURCES = tuple(
    CSRC / name for name in ("pair_pass.cc", "pair_adjoint.cc", "springs.cc", "pairs.cc")
)
HEADERS = (CSRC / "pair_common.h",)
TARGET = "sphjax_pair_pass"
ADJOINT = "sphjax_pair_adjoint"
SPRINGS_ADJOINT = "sphjax_springs_adjoint"
# the name of the compiled kernels' results, which a checkpointed step keeps for its
# backward pass instead of running the kernels again (``gradients.nested``)
KEPT = "sphjax_compiled"
SPRINGS = "sphjax_springs"
FIND_PAIRS = "sphjax_find_pairs"
FLAGS = ("-O3", "-march=native", "-fno-math-errno", "-std=c++17", "-shared", "-fPIC")
# the per-particle fields in the kernel's argument order; absent ones are passed empty
FIELDS = ("x", "v", "rho", "p", "m", "source", "L", "lap", "d", "wall", "fluid", "grad_rho")
# the columns csrc/pair_pass.cc keeps at fixed places: acc, drho and, if any, bsum
HEAD = (("acc", (0, 2)), ("drho", (2, 1)), ("bsum", (3, 6)))
# bit flags, as in csrc/pair_pass.cc
BOUNDARIES, CORR, WALLS, DIFFUSION, CORRECTED_CONTINUITY, WENDLAND, PERIODIC_X, PERIODIC_Y = (
    1 << b for b in range(8)
)


def _cpu_id() -> str:
    try:
        info = Path("/proc/cpuinfo").read_text()
        lines = [ln for ln in info.splitlines() if ln.startswith(("model name", "flags"))]
        return "\n".join(sorted(set(lines)))
    except OSError:
        return platform.processor() or platform.machine()


def _library() -> Path:
    """The compiled kernels, built into the cache if they are not there yet."""
    include = jax.ffi.include_dir()
    sources = [src.read_text() for src in (*SOURCES, *HEADERS)]
    key = hashlib.sha256(
        "\n".join([*sources, " ".join(FLAGS), jax.__version__, _cpu_id()]).encode()
    ).hexdigest()[:16]
    cache = Path(os.environ.get("SPHJAX_CACHE", Path.home() / ".cache" / "sphjax"))
    lib = cache / f"sphjax-{key}.so"
    if lib.exists():
        return lib
    compiler = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
    if compiler is None:
        raise RuntimeError("no C++ compiler found (set CXX, or install g++)")
    cache.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache) as tmp:
        out = Path(tmp) / lib.name
        cmd = [compiler, *FLAGS, f"-I{include}", *map(str, SOURCES), "-o", str(out)]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stderr[-2000:]}")
        out.replace(lib)  # atomic: concurrent builds leave one complete library
    return lib


@functools.cache
def available() -> bool:
    """Whether the kernels are compiled and registered; warns once, with the reason, if not."""
    if jax.default_backend() != "cpu":
        return False
    try:
        handle = ctypes.cdll.LoadLibrary(str(_library()))
        for name, symbol in (
            (TARGET, handle.SphjaxPairPass),
            (ADJOINT, handle.SphjaxPairAdjoint),
            (SPRINGS, handle.SphjaxSprings),
            (SPRINGS_ADJOINT, handle.SphjaxSpringsAdjoint),
            (FIND_PAIRS, handle.SphjaxFindPairs),
        ):
            jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(symbol), platform="cpu")
    except (OSError, RuntimeError) as err:
        warnings.warn(
            f"the compiled pair kernels are unavailable, using XLA and jax-md (slower): {err}",
            stacklevel=2,
        )
        return False
    return True


def _leaves(tree) -> list:
    """The leaves of ``tree``, None and symbolic zeros among them."""
    return jax.tree.leaves(tree, is_leaf=lambda t: t is None or isinstance(t, SymbolicZero))


def _with_adjoint(call: Callable, xla: Callable, adjoint: Callable) -> Callable:
    """``call`` (a compiled kernel) with the derivatives of ``xla``, the same function in XLA.

    Forward mode runs the XLA form's JVP. That JVP enters a linear call whose transpose is
    ``adjoint(args, cotangents)`` (a compiled kernel): reverse mode runs the compiled adjoint,
    not the XLA form's. ``adjoint`` returns the cotangents of every argument, in its
    structure, None for the arguments that have none; the arguments whose tangent is zero
    are left out of the linear call (its transpose wants only tangents that vary). The
    results are named ``KEPT``, which a checkpointed step keeps (``gradients.KEEP``).
    """

    @jax.custom_jvp
    def run(*args):
        return call(*args)

    @functools.partial(run.defjvp, symbolic_zeros=True)
    def run_jvp(primals, tangents):
        dt = _leaves(tangents)
        live = [k for k, t in enumerate(dt) if t is not None and not isinstance(t, SymbolicZero)]

        def tangent(primals, dt):
            leaves, tree = jax.tree.flatten(primals, is_leaf=lambda t: t is None)

            def of_live(*values):
                args = list(leaves)
                for k, value in zip(live, values, strict=True):
                    args[k] = value
                return xla(*jax.tree.unflatten(tree, args))

            return jax.jvp(of_live, [leaves[k] for k in live], list(dt))[1]

        def transpose(primals, cts):
            cotangents = _leaves(adjoint(primals, [jnp.asarray(ct) for ct in cts]))
            return [cotangents[k] for k in live]

        out = jax.custom_derivatives.linear_call(tangent, transpose, primals, [dt[k] for k in live])
        return call(*primals), out

    def named(*args):
        return jax.tree.map(lambda a: checkpoint_name(a, KEPT), run(*args))

    return named


def _batched_linear_call(
    axis_data, args, dims, *, callee, transpose_thunk, num_callee_consts, num_res
):
    """``jax.custom_derivatives.linear_call`` under ``vmap``, which jax leaves undefined: a
    linear call of the callee and of its transpose, each mapped over the batch (every
    argument brought to a leading batch axis)."""
    size = axis_data.size
    args = [
        jnp.broadcast_to(a, (size, *jnp.shape(a))) if d is None else jnp.moveaxis(a, d, 0)
        for a, d in zip(args, dims, strict=True)
    ]
    consts, res, lin = (
        args[:num_callee_consts],
        args[num_callee_consts:][:num_res],
        args[num_callee_consts + num_res :],
    )

    def forward(r, x):
        return jax.vmap(lambda c, r, x: jaxpr_as_fun(callee)(*c, *r, *x))(*r, x)

    def transpose(r, ct):
        jaxpr, t_consts = transpose_thunk()
        return jax.vmap(lambda r, ct: jaxpr_as_fun(jaxpr)(*t_consts, *r, *ct))(r[1], ct)

    out = jax.custom_derivatives.linear_call(forward, transpose, (consts, res), lin)
    return out, [0] * len(out)


batch_linear_call(_batched_linear_call)


def pair_rates(
    kernel_name: str,
    h: float,
    nu: float,
    period,
    periodic: tuple[bool, ...],
    boundaries: bool,
    beta_max: float,
    corrected_continuity: bool,
    diffusion: float,
    columns: dict[str, tuple[int, int]],
    xla_rates,
):
    """``rates(f, i, j, i_in, j_in) -> (acc, drho, bsum, moment, grad_rho)``: the pass's
    sums over the outer pairs (i, j) and the inner pairs (i_in, j_in) from the per-particle
    fields ``f`` (``FIELDS``, absent ones None) of ``fluid.pair_pass``; the sums a scene
    does not use come back empty. ``columns`` is the pass's row layout (``fluid.column_map``:
    name -> (first column, width)); the loop keeps its sums in such rows. ``xla_rates``
    (same signature and results) gives the derivatives."""
    if any(columns.get(name, at) != at for name, at in HEAD):
        raise ValueError(f"the compiled pass needs the columns {HEAD} first, got {columns}")
    norm = NORMS[kernel_name][2]
    k = max(at + width for at, width in columns.values())  # the row's width
    period = np.asarray(period, np.float64)
    attrs = dict(
        k=np.int64(k),
        moment_at=np.int64(columns.get("moment", (0, 0))[0]),
        grad_at=np.int64(columns.get("grad_rho", (0, 0))[0]),
        h=np.float64(h),
        nu=np.float64(nu),
        beta_max=np.float64(beta_max),
        diffusion=np.float64(diffusion),
        norm_w=np.float64(norm / h**2),
        norm_f=np.float64(norm / h**4),
        period_x=np.float64(period[0]),
        period_y=np.float64(period[1]),
    )

    adjoint_attrs = {k: v for k, v in attrs.items() if k not in ("k", "moment_at", "grad_at")}

    def flags(f):
        return np.int64(
            BOUNDARIES * boundaries
            | CORR * (f["L"] is not None)
            | WALLS * (f["d"] is not None)
            | DIFFUSION * bool(diffusion)
            | CORRECTED_CONTINUITY * corrected_continuity
            | WENDLAND * (kernel_name == "wendland")
            | PERIODIC_X * bool(periodic[0])
            | PERIODIC_Y * bool(periodic[1])
        )

    def arguments(f, i, j, i_in, j_in):
        empty = jnp.zeros((0,), jnp.float64)
        fields = [empty if f[name] is None else f[name] for name in FIELDS]
        return fields + [a.astype(jnp.int32) for a in (i, j, i_in, j_in)]

    def call(f, i, j, i_in, j_in):
        n = f["x"].shape[0]
        widths = [columns.get(name, (0, 0))[1] for name in ("bsum", "moment", "grad_rho")]
        shapes = [(n, 2), (n,)] + [(n, w) if w else (0,) for w in widths]
        out = [jax.ShapeDtypeStruct(s, jnp.float64) for s in shapes]
        return tuple(
            jax.ffi.ffi_call(TARGET, out, vmap_method="sequential")(
                *arguments(f, i, j, i_in, j_in), flags=flags(f), **attrs
            )
        )

    def adjoint(primals, cts):
        """The fields' cotangents from those of the sums ``cts`` (csrc/pair_adjoint.cc)."""
        f = primals[0]
        out = [
            jax.ShapeDtypeStruct((0,) if f[k] is None else f[k].shape, jnp.float64) for k in FIELDS
        ]
        got = jax.ffi.ffi_call(ADJOINT, out, vmap_method="sequential")(
            *arguments(*primals), *cts, flags=flags(f), **adjoint_attrs
        )
        cotangents = {k: None if f[k] is None else ct for k, ct in zip(FIELDS, got, strict=True)}
        return (cotangents, None, None, None, None)

    return _with_adjoint(call, xla_rates, adjoint)


def _axes(periodic: tuple[bool, ...], period) -> dict:
    """The attributes of the two axes: periodic or not, and the period."""
    period = np.broadcast_to(np.asarray(period, np.float64), (2,))
    return dict(
        periodic_x=np.int64(periodic[0]),
        periodic_y=np.int64(periodic[1]),
        period_x=np.float64(period[0]),
        period_y=np.float64(period[1]),
    )


def springs(periodic: tuple[bool, ...], period, xla_springs):
    """``springs(x, act, spring_params, kind, particle_of, is_wall, i, j) -> (acc,
    activation)``: the platelet springs over the subset pairs (i, j) (``platelets``),
    ``spring_params`` = [K_ad, K_ag, d_ad, d_ag, r0, smoothing], ``particle_of`` the
    particle index of each subset slot; ``xla_springs`` (same signature) gives the
    derivatives."""
    attrs = _axes(periodic, period)

    def call(x, act, spring_params, kind, particle_of, is_wall, i, j):
        out = (jax.ShapeDtypeStruct(x.shape, x.dtype), jax.ShapeDtypeStruct(act.shape, act.dtype))
        ints = [a.astype(jnp.int32) for a in (kind, particle_of, is_wall, i, j)]
        return jax.ffi.ffi_call(SPRINGS, out, vmap_method="sequential")(
            x, ints[0], act, *ints[1:], spring_params, **attrs
        )

    def adjoint(primals, cts):
        """The cotangents of x, act and spring_params from those of (acc, activation)."""
        x, act, spring_params, *ints = primals
        out = [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in (x, act, spring_params)]
        ints = [a.astype(jnp.int32) for a in ints]
        got = jax.ffi.ffi_call(SPRINGS_ADJOINT, out, vmap_method="sequential")(
            x, ints[0], act, *ints[1:], spring_params, *cts, **attrs
        )
        return (*got, None, None, None, None, None)

    return _with_adjoint(call, xla_springs, adjoint)


def find_pairs(radius: float, periodic: tuple[bool, ...], period):
    """``find(x, role, exclude, capacity, capacity_in) -> (i, j, i_in, j_in, count)``: the
    pairs within ``radius`` (``neighbors``' ordered lists, padded with N), split by ``role``
    (or None) into the outer and inner lists, none of two ``exclude``d particles (or None);
    ``count`` holds each list's full number of pairs, which may exceed its capacity."""
    attrs = dict(radius=np.float64(radius), **_axes(periodic, period))

    def find(x, role, exclude, capacity: int, capacity_in: int):
        none = jnp.zeros((0,), jnp.int32)
        role = none if role is None else role.astype(jnp.int32)
        exclude = none if exclude is None else exclude.astype(jnp.int32)
        out = [jax.ShapeDtypeStruct((c,), jnp.int32) for c in (capacity,) * 2 + (capacity_in,) * 2]
        out.append(jax.ShapeDtypeStruct((2,), jnp.int32))
        x = jax.lax.stop_gradient(x).astype(jnp.float64)
        return jax.ffi.ffi_call(FIND_PAIRS, out, vmap_method="sequential")(
            x, role, exclude, **attrs
        )

    return find
