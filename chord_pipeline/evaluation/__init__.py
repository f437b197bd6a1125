from ..physics.lighting import chord_light, corner_lights, random_training_light, relit_lights
from .metrics import (
    LPIPS,
    aggregate,
    best_constant_error,
    evaluate,
    false_metal_fraction,
    format_quality_table,
    format_table,
    mean_absolute_error,
    metal_iou,
    normal_angular_error,
    psnr,
    roughness_ratio,
)

__all__ = [
    "LPIPS",
    "aggregate",
    "best_constant_error",
    "chord_light",
    "corner_lights",
    "evaluate",
    "false_metal_fraction",
    "format_quality_table",
    "format_table",
    "mean_absolute_error",
    "metal_iou",
    "normal_angular_error",
    "psnr",
    "random_training_light",
    "relit_lights",
    "roughness_ratio",
]
