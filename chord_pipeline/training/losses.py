"""The training objectives of the Chord estimator (paper sections 3 and 4.2).

- Pre-training phase: the v-prediction loss `||v_t - v_hat_t||^2` with `v_t = sqrt(a_t) eps - sqrt(1 - a_t) z_0`.
- Single-step phase (paper eq. 9): in image space, on the decoded maps `MAT = {b, n, r, m}`,

      L = ||MAT \\ n - MAT_hat \\ n||_1 + (1 - n_hat . n) + lambda ||Phi(MAT_hat) - Phi(MAT)||_1
          + ||R(MAT_hat; l) - R(MAT; l)||_1 + lambda ||Phi(R(MAT_hat; l)) - Phi(R(MAT; l))||_1

  with `Phi` VGG-16 features, `lambda = 0.005` and `l` 8 random directional lights per iteration. Every term has its
  own weight (`LossWeights`); a weight of 0 switches the term off and skips its computation, so the paper's
  ablations are configurations.

Conventions: every term is a mean over pixels (and channels) of one map or rendering; the pixel and perceptual terms
are summed over the maps they cover. Renderings are compared as displayable sRGB images in [0, 1] (the reference
renderer with its ambient term, clipped and encoded like the training inputs), which is also what VGG-16 expects.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from ..physics.color import linear_to_srgb
from ..physics.lighting import random_training_light
from ..physics.normals import decode_normal
from ..physics.render import Lights, render
from ..utils.validation import check_int, check_number
from .perceptual import PerceptualLoss

__all__ = [
    "LOSS_MAPS",
    "LossWeights",
    "normal_cosine_loss",
    "random_loss_lights",
    "render_for_loss",
    "single_step_loss",
    "v_prediction_loss",
]

# The maps of the single-step loss and the ones its pixel (L1) term covers (the normal has its cosine term).
LOSS_MAPS: tuple[str, ...] = ("basecolor", "normal", "roughness", "metalness")
L1_MAPS: tuple[str, ...] = ("basecolor", "roughness", "metalness")
PAPER_PERCEPTUAL_WEIGHT = 0.005
PAPER_RENDER_LIGHTS = 8


@dataclass(frozen=True)
class LossWeights:
    """Weights of the terms of paper eq. 9; 0 switches a term off.

    Args:
        pixel: L1 on basecolor, roughness and metalness.
        normal: `1 - cos` between predicted and true normals.
        perceptual: VGG-16 perceptual distance of the four maps (`lambda` = 0.005 in the paper).
        render: L1 between renderings of the predicted and true maps.
        render_perceptual: VGG-16 perceptual distance of those renderings (`lambda` = 0.005).
        num_render_lights: Random directional lights per iteration for the render terms (8 in the paper).
    """

    pixel: float = 1.0
    normal: float = 1.0
    perceptual: float = PAPER_PERCEPTUAL_WEIGHT
    render: float = 1.0
    render_perceptual: float = PAPER_PERCEPTUAL_WEIGHT
    num_render_lights: int = PAPER_RENDER_LIGHTS

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if name == "num_render_lights":
                check_int("num_render_lights", value, 1, expected="a positive integer")
            else:
                try:
                    check_number(name, value, 0.0)
                except ValueError:
                    raise ValueError(f"`{name}` loss weight must be a finite number >= 0, got {value!r}.") from None
        if not any(value > 0 for name, value in asdict(self).items() if name != "num_render_lights"):
            raise ValueError("At least one loss weight must be positive.")

    @property
    def needs_perceptual(self) -> bool:
        """Whether a VGG-16 is needed (a perceptual term is on)."""
        return self.perceptual > 0 or self.render_perceptual > 0

    @property
    def needs_render(self) -> bool:
        return self.render > 0 or self.render_perceptual > 0


def v_prediction_loss(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """`||v_t - v_hat_t||_2^2` averaged over elements (paper section 3, pre-training phase of section 4.2.1)."""
    if prediction.shape != target.shape:
        raise ValueError(f"`prediction` {tuple(prediction.shape)} and `target` {tuple(target.shape)} must match.")
    return torch.nn.functional.mse_loss(prediction.float(), target.float())


def normal_cosine_loss(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """`L_n = 1 - n_hat . n` (paper section 4.2.2) between encoded normal maps `[B, 3, H, W]`, averaged over pixels.

    Both maps are decoded to unit vectors first (`2 x - 1`, normalised), so the loss only sees directions."""
    if prediction.shape != target.shape or prediction.ndim != 4 or prediction.shape[1] != 3:
        raise ValueError(
            f"`prediction` {tuple(prediction.shape)} and `target` {tuple(target.shape)} must both be [B, 3, H, W]."
        )
    cosine = (decode_normal(prediction) * decode_normal(target)).sum(dim=1)  # [B,H,W]
    return (1.0 - cosine).mean()


def random_loss_lights(num_lights: int, generator: torch.Generator | None = None) -> Lights:
    """`num_lights` directional lights at random azimuths (paper section 4.2.2: "randomly sampled 8 times"), with the
    elevation of the training inputs (`random_training_light`), shared by the batch."""
    check_int("num_lights", num_lights, 1, expected="a positive integer")
    return Lights.cat([random_training_light(generator) for _ in range(num_lights)])


def render_for_loss(maps: dict[str, torch.Tensor], lights: Lights) -> torch.Tensor:
    """`R(MAT; l)` as the loss compares it: the reference renderer, clipped and sRGB encoded, `[B * L, 3, H, W]`."""
    lights = lights.to(maps["basecolor"].device, maps["basecolor"].dtype)
    radiance = render(maps["basecolor"], maps["normal"], maps["roughness"], maps["metalness"], lights, "reference")
    return linear_to_srgb(radiance).flatten(0, 1)


def single_step_loss(
    prediction: dict[str, torch.Tensor],
    target: dict[str, torch.Tensor],
    weights: LossWeights,
    lights: Lights | None = None,
    perceptual: PerceptualLoss | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The single-step phase loss (paper eq. 9).

    Args:
        prediction: Predicted `basecolor` `[B, 3, H, W]`, `normal` (encoded, `[B, 3, H, W]`), `roughness` and
            `metalness` `[B, 1, H, W]`, all in [0, 1].
        target: The ground truth, same keys and shapes.
        weights: The terms' weights.
        lights: The lights of the render terms (`random_loss_lights`); needed when a render term is on.
        perceptual: The VGG-16 loss; needed when a perceptual term is on.

    Returns:
        The weighted total and each computed term, unweighted and detached (`pixel`, `normal`, `perceptual`,
        `render`, `render_perceptual`), for logging.
    """
    for name, maps in (("prediction", prediction), ("target", target)):
        missing = [key for key in LOSS_MAPS if key not in maps]
        if missing:
            raise ValueError(f"`{name}` lacks the maps {missing}.")
    for key in LOSS_MAPS:
        if prediction[key].shape != target[key].shape:
            raise ValueError(
                f"`prediction[{key!r}]` {tuple(prediction[key].shape)} and `target[{key!r}]` "
                f"{tuple(target[key].shape)} must match."
            )
    if weights.needs_perceptual and perceptual is None:
        raise ValueError("`perceptual` is needed: a perceptual loss weight is positive.")
    if weights.needs_render and lights is None:
        raise ValueError("`lights` are needed: a render loss weight is positive.")

    terms: dict[str, torch.Tensor] = {}
    if weights.pixel > 0:
        terms["pixel"] = sum((prediction[key] - target[key]).abs().mean() for key in L1_MAPS)
    if weights.normal > 0:
        terms["normal"] = normal_cosine_loss(prediction["normal"], target["normal"])
    if weights.perceptual > 0:
        terms["perceptual"] = sum(perceptual(prediction[key], target[key]) for key in LOSS_MAPS)
    if weights.needs_render:
        rendered = render_for_loss(prediction, lights)  # [B*L,3,H,W]
        with torch.no_grad():
            reference = render_for_loss(target, lights)
        if weights.render > 0:
            terms["render"] = (rendered - reference).abs().mean()
        if weights.render_perceptual > 0:
            terms["render_perceptual"] = perceptual(rendered, reference)
    total = sum(getattr(weights, name) * value for name, value in terms.items())
    return total, {name: value.detach() for name, value in terms.items()}
