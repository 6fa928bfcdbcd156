"""Ready-made scenes: the paper's vessel and the analytic validation cases."""

from sphjax.scenes.channels import (
    constriction,
    couette,
    diffusion_box,
    poiseuille,
    taylor_green,
    womersley,
)
from sphjax.scenes.vessel import vessel

SCENES = {
    "vessel": vessel,
    "poiseuille": poiseuille,
    "couette": couette,
    "taylor-green": taylor_green,
    "womersley": womersley,
    "constriction": constriction,
}

__all__ = [
    "SCENES",
    "constriction",
    "couette",
    "diffusion_box",
    "poiseuille",
    "taylor_green",
    "vessel",
    "womersley",
]
