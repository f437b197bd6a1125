"""The paper's evaluation (section 5.3): per-map PSNR and LPIPS, normal angular error, and relit comparisons; and
the figures issue 12 asks of roughness and metalness: the roughness error against the best constant, false metal on
dielectrics and the IoU of the metal.

LPIPS needs pretrained network weights (the `lpips` package and torchvision's AlexNet). They are used only if they
are already on this machine; otherwise every LPIPS entry is reported as skipped, with the reason, never as a number.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import torch

from ..maps import MAP_PROPERTIES
from ..physics.color import linear_to_srgb
from ..physics.lighting import relit_lights
from ..physics.normals import convert_normal_convention, decode_normal
from ..physics.render import render
from ..utils.validation import check_image_tensor, check_same_size

EVALUATED_MAPS: tuple[str, ...] = ("basecolor", "normal", "roughness", "metalness", "height")
# PSNR of identical maps is infinite; report it capped (MSE floored at 1e-10), as a finite number JSON can hold.
PSNR_CAP_DB = 100.0
# A pixel is metal where its metalness is above this (predicted and true alike).
METAL_THRESHOLD = 0.5
# A material is a dielectric (scored by its false metal) below this fraction of truly metal pixels, and a metal
# (scored by the IoU of its metal) from it on.
METAL_FRACTION = 0.01


def _check_pair(prediction: torch.Tensor, target: torch.Tensor, channels: int | None = None) -> None:
    """Both maps `[B, C, H, W]` in [0, 1] (with `channels` channels if given) and of the same shape."""
    check_image_tensor("prediction", prediction, channels=channels)
    check_image_tensor("target", target, channels=channels)
    if prediction.shape != target.shape:
        raise ValueError(f"`prediction` {tuple(prediction.shape)} and `target` {tuple(target.shape)} must match.")


def psnr(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Peak signal-to-noise ratio in dB for values in [0, 1], per image `[B]`: `10 log10(1 / MSE)`, capped at 100."""
    _check_pair(prediction, target)
    return _psnr(prediction, target)


def _psnr(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """`psnr` of maps already checked (a benchmark's large relit stacks are not scanned again)."""
    mse = (prediction.double() - target.double()).pow(2).flatten(1).mean(dim=1)
    return (10.0 * torch.log10(1.0 / mse.clamp(min=10 ** (-PSNR_CAP_DB / 10)))).float()


def normal_angular_error(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean angle in degrees between decoded normal maps `[B, 3, H, W]`, per image `[B]`."""
    _check_pair(prediction, target, channels=3)
    a, b = decode_normal(prediction.double()), decode_normal(target.double())
    # atan2(|a x b|, a . b) rather than acos(a . b): acos loses all precision near 0 degrees (identical float32
    # normals would otherwise read as ~0.01 degrees apart).
    sine, cosine = torch.linalg.cross(a, b, dim=1).norm(dim=1), (a * b).sum(dim=1)
    # A zero vector (an encoded (0.5, 0.5, 0.5)) is no direction: count it as 90 degrees off, as acos(0) would.
    angle = torch.where((sine == 0) & (cosine == 0), torch.full_like(sine, torch.pi / 2), torch.atan2(sine, cosine))
    return torch.rad2deg(angle).flatten(1).mean(dim=1).float()


def mean_absolute_error(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean absolute difference per image `[B]` of two maps `[B, C, H, W]` in [0, 1] of the same shape."""
    _check_pair(prediction, target)
    return (prediction.double() - target.double()).abs().flatten(1).mean(dim=1).float()


def best_constant_error(target: torch.Tensor) -> torch.Tensor:
    """The smallest mean absolute error a constant map can reach against `target` `[B, C, H, W]`, per image `[B]`.

    It is the error of the median (any value between the two middle values when the count is even: the lower
    one is used), the floor an estimator must beat to say anything about where a value changes.
    """
    check_image_tensor("target", target)
    flat = target.double().flatten(1)
    median = flat.median(dim=1, keepdim=True).values
    return (flat - median).abs().mean(dim=1).float()


def false_metal_fraction(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The fraction of truly dielectric pixels (`target <= METAL_THRESHOLD`) predicted metal
    (`prediction > METAL_THRESHOLD`), per image `[B]` of metalness maps `[B, 1, H, W]`; 0 where no pixel is
    dielectric."""
    _check_pair(prediction, target, channels=1)
    dielectric = (target <= METAL_THRESHOLD).flatten(1)
    false = ((prediction > METAL_THRESHOLD).flatten(1) & dielectric).sum(dim=1)
    return (false / dielectric.sum(dim=1).clamp(min=1)).float()


def metal_iou(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Intersection over union of the predicted and the true metal (metalness above `METAL_THRESHOLD`), per image
    `[B]` of metalness maps `[B, 1, H, W]`; 1 where neither has any metal."""
    _check_pair(prediction, target, channels=1)
    predicted, true = (prediction > METAL_THRESHOLD).flatten(1), (target > METAL_THRESHOLD).flatten(1)
    union = (predicted | true).sum(dim=1)
    iou = (predicted & true).sum(dim=1).double() / union.clamp(min=1)
    return torch.where(union > 0, iou, torch.ones_like(iou)).float()


def true_metal_fraction(target: torch.Tensor) -> torch.Tensor:
    """The fraction of pixels that are metal (metalness above `METAL_THRESHOLD`), per image `[B]` (float64, so that
    a count at the `METAL_FRACTION` boundary compares exactly)."""
    check_image_tensor("target", target, channels=1)
    return (target > METAL_THRESHOLD).flatten(1).double().mean(dim=1)


def roughness_metalness_scores(
    predicted: Mapping[str, torch.Tensor], truth: Mapping[str, torch.Tensor]
) -> dict[str, float]:
    """The roughness and metalness figures of issue 12 for batched maps, each averaged over the batch.

    Returns:
        `roughness/mae` (mean absolute error) and `roughness/mae_best_constant` (that of the best constant, the
        truth's median) always; `metalness/false_metal` (`false_metal_fraction`) averaged over the images whose
        true metal covers less than `METAL_FRACTION` of the pixels (dielectrics), and `metalness/iou`
        (`metal_iou`) over those with at least that much; a key is absent when no image qualifies.
    """
    results: dict[str, float] = {
        "roughness/mae": mean_absolute_error(predicted["roughness"], truth["roughness"]).mean().item(),
        "roughness/mae_best_constant": best_constant_error(truth["roughness"]).mean().item(),
    }
    metal = true_metal_fraction(truth["metalness"]) >= METAL_FRACTION  # [B]
    if not metal.all():
        false_metal = false_metal_fraction(predicted["metalness"], truth["metalness"])
        results["metalness/false_metal"] = false_metal[~metal].mean().item()
    if metal.any():
        results["metalness/iou"] = metal_iou(predicted["metalness"], truth["metalness"])[metal].mean().item()
    return results


class LPIPS:
    """LPIPS (Zhang et al. 2018) if its weights are on this machine; `available` and `reason` say whether."""

    BACKBONE_FILES: dict[str, str] = {
        "alex": "alexnet-owt-7be5be79.pth",
        "vgg": "vgg16-397923af.pth",
        "squeeze": "squeezenet1_1-b8a52dc0.pth",
    }

    def __init__(self, net: str = "alex"):
        if net not in self.BACKBONE_FILES:
            raise ValueError(f"`net` must be one of {tuple(self.BACKBONE_FILES)}, got {net!r}.")
        self.model = None
        self.reason = ""
        try:
            import lpips  # noqa: F401
        except Exception as error:  # the package, or torchvision beneath it, is missing or broken
            self.reason = f"the `lpips` package could not be imported ({type(error).__name__}: {error})"
            return
        backbone = Path(torch.hub.get_dir()) / "checkpoints"
        if not (backbone / self.BACKBONE_FILES[net]).is_file():
            self.reason = f"the {net} backbone weights are not in {backbone} (no download is attempted)"
            return
        os.environ.setdefault("TORCH_HOME", str(Path(torch.hub.get_dir()).parent))
        import lpips

        try:
            self.model = lpips.LPIPS(net=net, verbose=False).eval()
        except Exception as error:  # a corrupt checkpoint, an lpips/torchvision version mismatch
            self.reason = f"the LPIPS model could not be built ({type(error).__name__}: {error})"

    @property
    def available(self) -> bool:
        return self.model is not None

    @torch.no_grad()
    def __call__(self, prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Per image `[B]`, images in [0, 1] with 1 or 3 channels."""
        if self.model is None:
            raise RuntimeError(f"LPIPS is not available: {self.reason}.")
        expand = (lambda x: x.expand(-1, 3, -1, -1)) if prediction.shape[1] == 1 else (lambda x: x)
        return self.model(expand(prediction) * 2 - 1, expand(target) * 2 - 1).flatten()


MAP_CHANNELS: dict[str, int] = {name: MAP_PROPERTIES[name].channels for name in EVALUATED_MAPS}


def _as_maps(material, name: str) -> dict[str, torch.Tensor]:
    """A `Material` or a mapping of `[B, C, H, W]` maps -> checked, batched float maps with a DirectX normal."""
    if isinstance(material, Mapping):
        maps = dict(material)
        convention = maps.pop("normal_convention", "directx")
    elif isinstance(getattr(material, "maps", None), Mapping) and hasattr(material, "normal_convention"):
        maps = {key: value[None] for key, value in material.maps.items() if isinstance(value, torch.Tensor)}
        convention = material.normal_convention
    else:
        raise ValueError(
            f"`{name}` must be a `Material` or a mapping of [B, C, H, W] maps, got {type(material).__name__}."
        )
    missing = [key for key in EVALUATED_MAPS if maps.get(key) is None]
    if missing:
        raise ValueError(f"`{name}` lacks the maps {missing}.")
    if convention not in ("directx", "opengl"):
        raise ValueError(f"`{name}` has an unknown normal_convention {convention!r} (expected 'directx' or 'opengl').")
    for key in EVALUATED_MAPS:
        check_image_tensor(f"{name}['{key}']", maps[key], channels=MAP_CHANNELS[key])
    if convention != "directx":
        maps["normal"] = convert_normal_convention(maps["normal"], convention, "directx")
    return {key: maps[key].float() for key in EVALUATED_MAPS}


def relight_srgb(material, lights=None) -> torch.Tensor:
    """Renders a material under the relit lights (reference renderer), displayable sRGB `[B * L, 3, H, W]`.

    Args:
        material: A `Material` or a mapping of `[B, C, H, W]` maps, as `evaluate` takes.
        lights: The lights (default: `relit_lights()`).
    """
    return _relight(_as_maps(material, "material"), lights)


def _relight(maps: Mapping[str, torch.Tensor], lights=None) -> torch.Tensor:
    """`relight_srgb` of maps already checked by `_as_maps`."""
    lights = relit_lights() if lights is None else lights
    radiance = render(maps["basecolor"], maps["normal"], maps["roughness"], maps["metalness"], lights)
    return linear_to_srgb(radiance).flatten(0, 1)


def evaluate(
    predicted,
    ground_truth,
    lpips: LPIPS | None | bool = None,
    lights=None,
    ground_truth_relit: torch.Tensor | None = None,
) -> dict[str, float | str]:
    """Compares a predicted material with its ground truth, as in the paper's Tables 2-3.

    Args:
        predicted: A `Material` or a mapping of `[B, C, H, W]` maps (`basecolor`, `normal`, `roughness`,
            `metalness`, `height`; optional `normal_convention`).
        ground_truth: The same for the ground truth.
        lpips: An `LPIPS` instance, `None` (or `True`) to make one (used if its weights are local), `False` to
            leave LPIPS out (no `lpips` entries at all). Pass one instance when evaluating many materials.
        lights: The relit lights (default: `relit_lights()`).
        ground_truth_relit: `relight_srgb(ground_truth, lights)` if already computed (a benchmark scoring several
            estimators on one material renders its ground truth once); `None` renders it here.

    Returns:
        A flat dict: `<map>/psnr`, `<map>/lpips` (or `<map>/lpips_skipped` with the reason), `normal/angular_error`
        (degrees), `relit/psnr`, `relit/lpips`, and the roughness and metalness figures of
        `roughness_metalness_scores` (`roughness/mae`, `roughness/mae_best_constant`, and `metalness/false_metal`
        for a dielectric or `metalness/iou` for a metal); each averaged over the batch.
    """
    pred = _as_maps(predicted, "predicted")
    truth = _as_maps(ground_truth, "ground_truth")
    check_same_size(
        **{f"predicted {k}": v for k, v in pred.items()}, **{f"ground_truth {k}": v for k, v in truth.items()}
    )
    if lpips is None or lpips is True:
        lpips = LPIPS()
    elif lpips is not False and not isinstance(lpips, LPIPS):
        raise ValueError(f"`lpips` must be an `LPIPS`, None, True or False, got {type(lpips).__name__}.")
    pairs = {key: (pred[key], truth[key]) for key in EVALUATED_MAPS}
    pred_relit = _relight(pred, lights)
    truth_relit = _relight(truth, lights) if ground_truth_relit is None else ground_truth_relit
    if not isinstance(truth_relit, torch.Tensor) or truth_relit.shape != pred_relit.shape:
        shape = tuple(truth_relit.shape) if isinstance(truth_relit, torch.Tensor) else type(truth_relit).__name__
        raise ValueError(
            f"`ground_truth_relit` must be the [B * L, 3, H, W] = {tuple(pred_relit.shape)} renderings of "
            f"`relight_srgb(ground_truth, lights)`, got {shape}."
        )
    pairs["relit"] = (pred_relit, truth_relit)
    results: dict[str, float | str] = {}
    for key, (p, t) in pairs.items():
        results[f"{key}/psnr"] = _psnr(p.clamp(0, 1), t.clamp(0, 1)).mean().item()  # maps checked by `_as_maps`
        if lpips is False:
            continue
        if lpips.available:
            results[f"{key}/lpips"] = lpips(p.clamp(0, 1), t.clamp(0, 1)).mean().item()
        else:
            results[f"{key}/lpips_skipped"] = lpips.reason
    results["normal/angular_error"] = normal_angular_error(pred["normal"], truth["normal"]).mean().item()
    results.update(roughness_metalness_scores(pred, truth))
    return results


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def aggregate(rows: Sequence[Mapping[str, float | str]]) -> dict[str, float | str]:
    """Means of numeric entries over samples, each over the rows that have it; text entries (skip reasons) are
    carried over once. Keys are the union over all rows, in order of first appearance."""
    if isinstance(rows, Mapping) or not isinstance(rows, Sequence) or not rows:
        raise ValueError("`rows` must be a non-empty sequence of evaluations (dicts from `evaluate`).")
    keys: dict[str, None] = {}
    for index, row in enumerate(rows):
        if not isinstance(row, Mapping):
            raise ValueError(f"`rows[{index}]` must be a mapping, got {type(row).__name__}.")
        keys.update(dict.fromkeys(row))
    out: dict[str, float | str] = {}
    for key in keys:
        values = [row[key] for row in rows if key in row]
        numbers = [value for value in values if _is_number(value)]
        if numbers and len(numbers) != len(values):
            raise ValueError(f"`rows` mixes numbers and text for {key!r}.")
        out[key] = sum(numbers) / len(numbers) if numbers else values[0]
    return out


def format_table(results: Mapping[str, Mapping[str, float | str]], label: str = "method") -> str:
    """A Markdown table shaped like the paper's Tables 2-3: one row per method, PSNR/LPIPS per map.

    Args:
        results: Row name (a method, or a material for a per-material table) -> results of `evaluate` or
            `aggregate`.
        label: The header of the first column.

    Returns:
        The table; LPIPS cells read "skipped" (the reason follows the table) or "-" when LPIPS was left out.
    """
    columns = [*EVALUATED_MAPS, "relit"]
    header = f"| {label} | " + " | ".join(f"{c} PSNR ↑ | {c} LPIPS ↓" for c in columns) + " | normal error (deg) ↓ |"
    rule = "| --- |" + " --- | --- |" * len(columns) + " --- |"
    lines = [header, rule]
    reasons: dict[str, None] = {}
    for method, row in results.items():
        required = [f"{column}/psnr" for column in columns] + ["normal/angular_error"]
        missing = [key for key in required if not _is_number(row.get(key))]
        if missing:
            raise ValueError(f"`results[{method!r}]` lacks the numbers {missing}.")
        cells = []
        for column in columns:
            cells.append(f"{row[f'{column}/psnr']:.2f}")
            value = row.get(f"{column}/lpips")
            if _is_number(value):
                cells.append(f"{value:.3f}")
            elif f"{column}/lpips_skipped" in row:
                cells.append("skipped")
                reasons[str(row[f"{column}/lpips_skipped"])] = None
            else:
                cells.append("-")
        lines.append(f"| {method} | " + " | ".join(cells) + f" | {row['normal/angular_error']:.1f} |")
    for reason in reasons:
        lines.append("")
        lines.append(f"LPIPS skipped: {reason}.")
    return "\n".join(lines)


def roughness_ratio(row: Mapping[str, float | str]) -> float | None:
    """`roughness/mae` over `roughness/mae_best_constant` of one row of results; `None` without both numbers or
    when the best constant is exact (a constant true roughness).

    For a row of `aggregate`d results this is the ratio of the means over the materials, mean(MAE) / mean(best
    constant MAE), not the mean of per-material ratios, which a near-constant material would blow up.
    """
    mae, best = row.get("roughness/mae"), row.get("roughness/mae_best_constant")
    if not (_is_number(mae) and _is_number(best)) or best <= 0:
        return None
    return mae / best


QUALITY_TABLE_NOTE = (
    "Roughness ratio: mean roughness MAE over the mean MAE of the best constant (each material's median true "
    "roughness), the means taken over the row's materials (a material row: its own ratio); 1 is no better than "
    f"the best constant. False metal: the share of truly dielectric pixels predicted metal (metalness > "
    f"{METAL_THRESHOLD}), on materials with less than {METAL_FRACTION:.0%} true metal. Metal IoU: predicted metal "
    f"against true metal, on materials with at least {METAL_FRACTION:.0%} true metal. '-': no such material."
)


def format_quality_table(
    results: Mapping[str, Mapping[str, float | str]], label: str = "method", note: bool = True
) -> str:
    """A Markdown table of the roughness and metalness figures (`roughness_metalness_scores`), one row per method.

    Args:
        results: Row name (a method, a family or a material) -> results of `evaluate` or `aggregate`.
        label: The header of the first column.
        note: Follow the table with `QUALITY_TABLE_NOTE`, which says how each figure is defined.

    Returns:
        The table: roughness MAE, best-constant MAE, their ratio, false metal on dielectrics in percent, metal
        IoU; "-" where a row has no such figure.
    """
    header = (
        f"| {label} | roughness MAE ↓ | best constant MAE | roughness MAE / best constant ↓ "
        "| false metal on dielectrics % ↓ | metal IoU ↑ |"
    )
    lines = [header, "| --- | --- | --- | --- | --- | --- |"]

    def cell(value: object, scale: float = 1.0, digits: int = 3) -> str:
        return f"{value * scale:.{digits}f}" if _is_number(value) else "-"

    for name, row in results.items():
        cells = [
            cell(row.get("roughness/mae")),
            cell(row.get("roughness/mae_best_constant")),
            cell(roughness_ratio(row), digits=2),
            cell(row.get("metalness/false_metal"), scale=100.0, digits=2),
            cell(row.get("metalness/iou")),
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join([*lines, "", QUALITY_TABLE_NOTE] if note else lines)
