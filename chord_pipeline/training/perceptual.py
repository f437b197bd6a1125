"""VGG-16 features for the perceptual loss terms of the single-step phase (paper eq. 9, `Phi`; Johnson et al. 2016).

The network is VGG-16 (Simonyan & Zisserman 2015, configuration "D"), built here in plain torch with the layer
indices of torchvision's `vgg16().features`, so torchvision's ImageNet weights load by name. Only its convolutional
part up to `relu4_3` is built; the loss compares the activations after `relu1_2`, `relu2_2`, `relu3_3` and `relu4_3`.

Weights are read from safetensors only (never from a pickle): a local file (`weights=` or `$CHORD_VGG16_WEIGHTS`),
else the hub repository `timm/vgg16.tv_in1k` (torchvision's VGG-16 weights in safetensors; timm names the layers as
torchvision does), downloaded through `huggingface_hub`, whose cache and `HF_HUB_OFFLINE` apply. When none can be
read, `PerceptualWeightsUnavailable` says why and how to proceed.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import torch
from torch import nn

__all__ = [
    "DEFAULT_VGG16_REPO",
    "PERCEPTUAL_LAYERS",
    "VGG16_WEIGHTS_ENV",
    "PerceptualLoss",
    "PerceptualWeightsUnavailable",
    "VGG16Features",
    "load_vgg16_features",
]

# VGG-16, configuration D: output channels per 3x3 convolution, "M" for a 2x2 max pool. Up to conv4_3 only.
_VGG16_LAYOUT: tuple[int | str, ...] = (64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512)
# Indices of the compared ReLU outputs in torchvision's `features` (relu1_2, relu2_2, relu3_3, relu4_3).
PERCEPTUAL_LAYERS: tuple[int, ...] = (3, 8, 15, 22)
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
VGG16_WEIGHTS_ENV = "CHORD_VGG16_WEIGHTS"
DEFAULT_VGG16_REPO = "timm/vgg16.tv_in1k"
DEFAULT_VGG16_FILENAME = "model.safetensors"
_FEATURE_KEY = re.compile(r"(?:^|\.)features\.(\d+)\.(weight|bias)$")


class PerceptualWeightsUnavailable(RuntimeError):
    """The VGG-16 weights of the perceptual loss terms could not be read; the message says how to proceed."""


def _how_to_proceed() -> str:
    return (
        f"Pass a local safetensors file of torchvision's VGG-16 (`--vgg16_weights PATH` or ${VGG16_WEIGHTS_ENV}), "
        f"let huggingface_hub download '{DEFAULT_VGG16_REPO}' (unset HF_HUB_OFFLINE), or switch the perceptual "
        "terms off (`--perceptual_weight 0 --render_perceptual_weight 0`)."
    )


class VGG16Features(nn.Module):
    r"""The convolutional part of VGG-16 up to `relu4_3`, returning the activations the perceptual loss compares.

    Layers are numbered as in torchvision's `vgg16().features` (`features.0` is conv1_1, `features.2` conv1_2, ...),
    so its state dict loads by name. Frozen and in eval mode after construction.

    Inputs are images in [0, 1] (`[B, 3, H, W]`, or `[B, 1, H, W]` repeated to 3 channels), normalised with the
    ImageNet statistics torchvision's weights were trained with.
    """

    def __init__(self) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        channels = 3
        for entry in _VGG16_LAYOUT:
            if entry == "M":
                layers.append(nn.MaxPool2d(kernel_size=2, stride=2))
            else:
                layers += [nn.Conv2d(channels, int(entry), kernel_size=3, padding=1), nn.ReLU()]
                channels = int(entry)
        self.features = nn.Sequential(*layers)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.requires_grad_(False).eval()

    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        """`[B, 1 or 3, H, W]` in [0, 1] -> the activations at `PERCEPTUAL_LAYERS`, one `[B, C_l, H_l, W_l]` each."""
        if image.ndim != 4 or image.shape[1] not in (1, 3):
            raise ValueError(f"`image` must be [B, 1 or 3, H, W], got shape {tuple(image.shape)}.")
        if image.shape[1] == 1:
            image = image.expand(-1, 3, -1, -1)
        dtype = self.mean.dtype
        hidden = (image.to(dtype) - self.mean) / self.std
        outputs = []
        for index, layer in enumerate(self.features):
            hidden = layer(hidden)
            if index in PERCEPTUAL_LAYERS:
                outputs.append(hidden)
        return outputs


def _features_state_dict(
    state_dict: dict[str, torch.Tensor], expected: dict[str, torch.Tensor], source: str
) -> dict[str, torch.Tensor]:
    """Picks the `features.N.{weight,bias}` tensors `expected` names, whatever prefix the file puts before them
    (`features.`, `model.features.`, ...), and drops the classifier."""
    found: dict[str, torch.Tensor] = {}
    for key, value in state_dict.items():
        match = _FEATURE_KEY.search(key)
        if match is None:
            continue
        name = f"{match.group(1)}.{match.group(2)}"
        if name in expected:
            if name in found:
                raise PerceptualWeightsUnavailable(f"{source} holds two tensors for VGG-16 layer `features.{name}`.")
            found[name] = value
    missing = sorted(set(expected) - set(found), key=lambda name: int(name.split(".")[0]))
    if missing:
        raise PerceptualWeightsUnavailable(
            f"{source} is not a VGG-16 state dict in torchvision's layout: no tensors for "
            f"{', '.join('features.' + name for name in missing[:4])}"
            f"{f' and {len(missing) - 4} more' if len(missing) > 4 else ''}. " + _how_to_proceed()
        )
    for name, value in found.items():
        if value.shape != expected[name].shape:
            raise PerceptualWeightsUnavailable(
                f"{source}: `features.{name}` has shape {tuple(value.shape)}, VGG-16 needs "
                f"{tuple(expected[name].shape)}. " + _how_to_proceed()
            )
    return found


def _download_default_weights() -> Path:
    from huggingface_hub import hf_hub_download
    from huggingface_hub.errors import HfHubHTTPError, LocalEntryNotFoundError

    try:
        return Path(hf_hub_download(repo_id=DEFAULT_VGG16_REPO, filename=DEFAULT_VGG16_FILENAME))
    except LocalEntryNotFoundError as error:
        offline = os.environ.get("HF_HUB_OFFLINE", "").strip().lower() in ("1", "true", "yes", "on")
        why = (
            "HF_HUB_OFFLINE is set and they are not in the local hub cache"
            if offline
            else "the hub could not be reached and they are not in the local hub cache"
        )
        raise PerceptualWeightsUnavailable(
            f"The VGG-16 weights of the perceptual loss terms are not available: {why}. " + _how_to_proceed()
        ) from error
    except (HfHubHTTPError, OSError) as error:
        raise PerceptualWeightsUnavailable(
            f"The VGG-16 weights of the perceptual loss terms could not be downloaded from '{DEFAULT_VGG16_REPO}' "
            f"({type(error).__name__}: {error}). " + _how_to_proceed()
        ) from error


def load_vgg16_features(weights: str | os.PathLike | None = None) -> VGG16Features:
    """VGG-16 features with pretrained weights, read from safetensors.

    Args:
        weights: A local `.safetensors` file holding torchvision's VGG-16 (keys `features.N.weight` / `.bias`, any
            prefix before `features.`; the classifier is ignored). Defaults to `$CHORD_VGG16_WEIGHTS`, else the
            hub repository `timm/vgg16.tv_in1k`.

    Raises:
        PerceptualWeightsUnavailable: naming the reason (no such file, not safetensors, wrong layout, offline with
            an empty cache, ...) and how to proceed.
    """
    if weights is None:
        weights = os.environ.get(VGG16_WEIGHTS_ENV) or None
    if weights is None:
        path = _download_default_weights()
        source = f"'{DEFAULT_VGG16_REPO}'"
    else:
        path = Path(weights).expanduser()
        source = f"the VGG-16 weights file {str(path)!r}"
        if not path.is_file():
            raise PerceptualWeightsUnavailable(f"{source} does not exist. " + _how_to_proceed())
    from safetensors.torch import load_file

    try:
        state_dict = load_file(str(path))
    except Exception as error:  # safetensors raises its own error types for files that are not safetensors
        raise PerceptualWeightsUnavailable(
            f"{source} is not a readable safetensors file ({type(error).__name__}: {error}); only safetensors are "
            "read, never pickles. " + _how_to_proceed()
        ) from error
    model = VGG16Features()
    found = _features_state_dict(state_dict, model.features.state_dict(), source)
    model.features.load_state_dict({name: value.float() for name, value in found.items()})
    return model


class PerceptualLoss(nn.Module):
    r"""`||Phi(prediction) - Phi(target)||_1` with VGG-16 features (paper eq. 9): the mean absolute difference of the
    activations of each compared layer, summed over the layers.

    Args:
        features (`VGG16Features`): The (pretrained, frozen) feature network.
    """

    def __init__(self, features: VGG16Features) -> None:
        super().__init__()
        if not isinstance(features, VGG16Features):
            raise ValueError(f"`features` must be a VGG16Features, got {type(features).__name__}.")
        self.features = features

    def forward(self, prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Images `[B, 1 or 3, H, W]` in [0, 1] (the target carries no gradient) -> a scalar."""
        if prediction.shape != target.shape:
            raise ValueError(f"`prediction` {tuple(prediction.shape)} and `target` {tuple(target.shape)} must match.")
        predicted = self.features(prediction)
        with torch.no_grad():
            reference = self.features(target)
        return sum((p - r).abs().mean() for p, r in zip(predicted, reference, strict=True))
