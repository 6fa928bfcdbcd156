"""sphjax: differentiable weakly compressible SPH for low-Reynolds blood flow."""

import jax

jax.config.update("jax_enable_x64", True)

from sphjax import scenes  # noqa: E402
from sphjax.scene import Fluid, Geometry, Numerics, Platelets, Scales, Scene, SceneError  # noqa: E402
from sphjax.simulation import NonFiniteError, Simulation, build  # noqa: E402
from sphjax.state import Params, State  # noqa: E402

__all__ = [
    "Fluid",
    "Geometry",
    "NonFiniteError",
    "Numerics",
    "Params",
    "Platelets",
    "Scales",
    "Scene",
    "SceneError",
    "Simulation",
    "State",
    "build",
    "scenes",
]
