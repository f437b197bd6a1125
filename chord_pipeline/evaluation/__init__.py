from ..physics.lighting import chord_light, corner_lights, random_training_light, relit_lights
from .metrics import LPIPS, aggregate, evaluate, format_table, normal_angular_error, psnr

__all__ = [
    "LPIPS",
    "aggregate",
    "chord_light",
    "corner_lights",
    "evaluate",
    "format_table",
    "normal_angular_error",
    "psnr",
    "random_training_light",
    "relit_lights",
]
