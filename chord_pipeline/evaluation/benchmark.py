"""A benchmark on procedural materials with exact ground truth: render, estimate, compare (paper section 5.3).

`procedural_test_set()` is the held-out test set: every procedural family at the fixed `TEST_SEEDS` (1000, 1001).
Training data drawn with `random_material(seed)` for seeds counted up from 0 never reaches them as long as fewer
than 1000 training materials are drawn; keep training seeds below `TEST_SEEDS[0]` to keep the set held out. It holds
out seeds, not kinds: `chord_pipeline.evaluation.unseen` makes materials of kinds no family makes, and
`chord_pipeline.evaluation.sets` names both sets.

`run_benchmark` renders each test material with the reference renderer (`mode="reference"`, displayed through
`linear_to_srgb`) as the estimator's input, under

- `"corners"`: the paper's four corner directional lights (`corner_lights()`), one input image per light, or
- `"chord"`: the convention of Chord's generated training images, one directional light from the top-left
  (`chord_light()`),

and compares each estimate with the ground truth through `evaluate`. Estimators see the image only and estimate the
light themselves; `give_light=True` passes the true light direction as `light_direction=` instead, an oracle setting
that the results record and the table labels. Results are averaged per method, per family (or unseen kind) and per
material; `BenchmarkResults.table()` is the paper's table, `quality_table()` the roughness and metalness figures.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from ..materials import Material
from ..physics.color import linear_to_srgb
from ..physics.lighting import chord_light, corner_lights
from ..physics.render import Lights, render
from ..utils.validation import check_int
from .metrics import EVALUATED_MAPS, LPIPS, aggregate, evaluate, format_quality_table, format_table, relight_srgb

TEST_SEEDS: tuple[int, ...] = (1000, 1001)
LIGHTINGS: tuple[str, ...] = ("corners", "chord")
# The test materials' parameters are drawn from a stream of their own (as `random_material` does), so the test set
# is varied within each family.
_PARAMS_SEED_OFFSET = 0x5EED

Estimator = Callable[..., Any]


def check_seeds(seeds: Sequence[int]) -> None:
    """Checks that `seeds` is a non-empty sequence of distinct non-negative integers (a test set's seeds)."""
    if isinstance(seeds, (int, str)) or not isinstance(seeds, Sequence) or not seeds:
        raise ValueError(f"`seeds` must be a non-empty sequence of integers, got {seeds!r}.")
    for seed in seeds:
        check_int("seeds", seed, 0, expected="non-negative integers (each)")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"`seeds` must be distinct, got {list(seeds)}.")


def check_names(names: Sequence[str] | None, known: Sequence[str], argument: str) -> list[str]:
    """`names` (`None`: all of `known`) checked against `known`, duplicates dropped, in their order; a `ValueError`
    naming `argument` otherwise."""
    if names is None:
        return list(known)
    if isinstance(names, str) or not isinstance(names, Sequence) or not names:
        raise ValueError(f"`{argument}` must be None or a non-empty sequence of names, got {names!r}.")
    unknown = [name for name in names if name not in known]
    if unknown:
        raise ValueError(f"`{argument}` has unknown names {unknown}; expected names from {tuple(known)}.")
    return list(dict.fromkeys(names))


def procedural_test_set(
    size: int = 256, seeds: Sequence[int] = TEST_SEEDS, families: Sequence[str] | None = None
) -> list[tuple[str, Material]]:
    """The procedural test set: one material per family and seed, named `<family>_<seed>`.

    Args:
        size: Map size in pixels (square), at least 16.
        seeds: Material seeds; the defaults (1000, 1001) are held out from training seeds counted up from 0.
        families: Procedural families (default: all of `FAMILIES`, in their order).

    Returns:
        `(name, material)` pairs, families in the given order, seeds within each family. The family's parameters
        are drawn from the seed (`sample_params`), and recorded with the family in each material's metadata.
    """
    from ..procedural import FAMILIES, generate_material, sample_params

    check_seeds(seeds)
    materials = []
    for family in check_names(families, tuple(FAMILIES), "families"):
        for seed in seeds:
            chooser = torch.Generator().manual_seed(seed + _PARAMS_SEED_OFFSET)
            material = generate_material(family, size, seed, **sample_params(family, chooser))
            materials.append((f"{family}_{seed}", material))
    return materials


def trivial_estimate(image: torch.Tensor, light_direction: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """The trivial prediction, a floor for any estimator: basecolor = the input image, a flat normal (0.5, 0.5, 1),
    roughness 0.5, metalness 0 and height 0.5 (`light_direction` is accepted and ignored).

    Args:
        image: `[B, 3, H, W]` sRGB in [0, 1].

    Returns:
        `[B, C, H, W]` maps by name.
    """
    if not isinstance(image, torch.Tensor) or image.ndim != 4 or image.shape[1] != 3:
        shape = tuple(image.shape) if isinstance(image, torch.Tensor) else type(image).__name__
        raise ValueError(f"`image` must be a torch.Tensor of shape [B, 3, H, W], got {shape}.")
    single = image[:, :1].float()
    return {
        "basecolor": image.float().clamp(0, 1),
        "normal": torch.cat([torch.full_like(single, 0.5), torch.full_like(single, 0.5), torch.ones_like(single)], 1),
        "roughness": torch.full_like(single, 0.5),
        "metalness": torch.zeros_like(single),
        "height": torch.full_like(single, 0.5),
    }


def at_native_size(estimator: Estimator) -> Estimator:
    """A `MaterialEstimator` (`ChordPipeline`, `ClassicChordEstimator`, ...) as `run_benchmark` calls it: at the
    input's own size (`processing_resolution=0`), with tensor maps (`output_type="pt"`), other arguments (the
    oracle `light_direction`) passed through."""
    if not callable(estimator):
        raise ValueError(f"`estimator` must be callable, got {type(estimator).__name__}.")

    def estimate(image: torch.Tensor, **kwargs: Any) -> Any:
        return estimator(image, processing_resolution=0, output_type="pt", **kwargs)

    return estimate


def evaluation_lights(lighting: str) -> Lights:
    """The input lights of a benchmark setting: `"corners"` (four) or `"chord"` (one, from the top-left)."""
    if lighting == "corners":
        return corner_lights()
    if lighting == "chord":
        return chord_light()
    raise ValueError(f"`lighting` must be one of {LIGHTINGS}, got {lighting!r}.")


def render_inputs(material: Material, lights: Lights) -> torch.Tensor:
    """The estimator's inputs: `material` rendered by the reference renderer, sRGB, `[L, 3, H, W]` (one per light)."""
    if material.normal_convention != "directx":
        material = material.with_normal_convention("directx")
    radiance = render(
        material.basecolor[None],
        material.normal[None],
        material.roughness[None],
        material.metalness[None],
        lights,
        mode="reference",
    )
    return linear_to_srgb(radiance[0])


def prediction_maps(output: Any) -> dict[str, Any]:
    """An estimator's output as a mapping `evaluate` accepts.

    Accepts a `Material`, a mapping of `[B, C, H, W]` tensors (a `ChordPipelineOutput` with `output_type="pt"` is
    one), an object with the map attributes, and `[B, H, W, C]` numpy arrays (`output_type="np"`).
    """
    if isinstance(output, Material):
        return output
    if isinstance(output, Mapping):
        values = dict(output)
    elif all(hasattr(output, name) for name in EVALUATED_MAPS):
        values = {name: getattr(output, name) for name in EVALUATED_MAPS}
    else:
        raise ValueError(
            "an estimator must return a Material, a mapping of maps or an object with the attributes "
            f"{EVALUATED_MAPS}, got {type(output).__name__}."
        )
    maps: dict[str, Any] = {"normal_convention": values.get("normal_convention", "directx")}
    for name in EVALUATED_MAPS:
        value = values.get(name)
        if isinstance(value, np.ndarray) and value.ndim == 4:
            value = torch.from_numpy(np.ascontiguousarray(value)).permute(0, 3, 1, 2)
        if isinstance(value, torch.Tensor):
            value = value.detach().float().cpu()
        elif value is not None:
            raise ValueError(
                f"the estimator's `{name}` must be a [B, C, H, W] tensor (use output_type='pt'), "
                f"got {type(value).__name__}."
            )
        maps[name] = value
    return maps


@dataclass
class BenchmarkResults:
    """What `run_benchmark` measured.

    Attributes:
        methods: Method -> metrics averaged over every input image of every material.
        families: Method -> family (or kind, see `material_group`) -> metrics averaged over its images.
        materials: Method -> material name -> metrics averaged over that material's input images.
        failed: Method -> material name -> why the estimate or its evaluation failed (left out of the means).
        skipped: What was not measured and why (`{"lpips": reason}`).
        settings: The benchmark's settings (lighting, oracle light, sizes, materials).
    """

    methods: dict[str, dict[str, float | str]] = field(default_factory=dict)
    families: dict[str, dict[str, dict[str, float | str]]] = field(default_factory=dict)
    materials: dict[str, dict[str, dict[str, float | str]]] = field(default_factory=dict)
    failed: dict[str, dict[str, str]] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)

    def table(self) -> str:
        """The per-method Markdown table (`format_table`), labelled with the lighting and oracle setting."""
        return format_table(self.methods, label=method_label(self.settings))

    def quality_table(self, note: bool = True) -> str:
        """The per-method roughness and metalness table (`format_quality_table`, with its note unless `note` is
        False), labelled as `table`."""
        return format_quality_table(self.methods, label=method_label(self.settings), note=note)

    def to_dict(self) -> dict[str, Any]:
        return {
            "settings": self.settings,
            "methods": self.methods,
            "families": self.families,
            "materials": self.materials,
            "failed": self.failed,
            "skipped": self.skipped,
        }


def method_label(settings: Mapping[str, Any]) -> str:
    """The first column's header for a benchmark: `method (<lighting> lights[, ORACLE light])`."""
    label = f"method ({settings.get('lighting', '?')} lights"
    return label + (", ORACLE light given)" if settings.get("oracle_light") else ")")


def material_group(name: str, material: Material) -> str:
    """The group a material's results are averaged in: its procedural `family`, else its `kind` (the materials of
    `unseen_test_set`), else its own name."""
    for key in ("family", "kind"):
        group = material.metadata.get(key)
        if isinstance(group, str):
            return group
    return name


def run_benchmark(
    estimators: Mapping[str, Estimator],
    materials: Sequence[tuple[str, Material]],
    lighting: str = "corners",
    give_light: bool = False,
    lpips: LPIPS | bool | None = None,
    progress: Callable[[str], None] | None = None,
) -> BenchmarkResults:
    """Runs each estimator on renderings of each material and evaluates it against the ground truth.

    Args:
        estimators: Method name -> callable `image [1, 3, H, W] sRGB -> prediction`, the prediction a
            `ChordPipelineOutput`-like object or mapping of `[B, C, H, W]` maps, or a `Material` (see
            `prediction_maps`).
        materials: `(name, Material)` pairs, e.g. `procedural_test_set()`.
        lighting: `"corners"` (the paper's four corner lights, one input per light) or `"chord"` (one light from
            the top-left, the convention of Chord's training images).
        give_light: Oracle setting: call `estimator(image, light_direction=true_direction [1, 3])` with the true
            light (directional, in the renderer's (row, col, z) frame, elevation component sqrt(0.5)); otherwise the
            estimator gets the image only.
        lpips: As in `evaluate` (`None`: LPIPS if its weights are local; `False`: left out).
        progress: Called with a short message before each estimate.

    Returns:
        A `BenchmarkResults`. A material whose estimate fails is recorded in `failed` and left out of the means.
    """
    if not isinstance(estimators, Mapping) or not estimators:
        raise ValueError("`estimators` must be a non-empty mapping from method name to callable.")
    for method, estimator in estimators.items():
        if not isinstance(method, str) or not method or not callable(estimator):
            raise ValueError(f"`estimators` must map non-empty names to callables, got {method!r}: {estimator!r}.")
    if isinstance(materials, Mapping) or not isinstance(materials, Sequence) or not materials:
        raise ValueError("`materials` must be a non-empty sequence of (name, Material) pairs.")
    for item in materials:
        if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[1], Material)):
            raise ValueError(f"`materials` must hold (name, Material) pairs, got {item!r}.")
    names = [name for name, _ in materials]
    if len(set(names)) != len(names):
        raise ValueError("`materials` names must be distinct.")
    lights = evaluation_lights(lighting)
    if not isinstance(give_light, bool):
        raise ValueError(f"`give_light` must be a bool, got {give_light!r}.")
    if lpips is None or lpips is True:
        lpips = LPIPS()  # made once for all evaluations

    results = BenchmarkResults(
        settings={
            "lighting": lighting,
            "input_lights": [[round(float(v), 6) for v in vector] for vector in lights.vectors.reshape(-1, 3)],
            "input_render": "reference renderer (mode='reference', ambient 0.3 * albedo), linear_to_srgb",
            "oracle_light": give_light,
            "materials": names,
            "size": list(materials[0][1].size),
        }
    )
    if isinstance(lpips, LPIPS) and not lpips.available:
        results.skipped["lpips"] = lpips.reason
    elif lpips is False:
        results.skipped["lpips"] = "left out (lpips=False)"
    inputs = {name: render_inputs(material, lights) for name, material in materials}
    relit: dict[str, torch.Tensor] = {}  # the ground truth's relit renderings, made once per material
    directions = lights.vectors.reshape(-1, 3)
    for method, estimator in estimators.items():
        rows_by_material: dict[str, list[dict[str, float | str]]] = {}
        failed: dict[str, str] = {}
        for name, material in materials:
            if progress is not None:
                progress(f"{method}: {name}")
            rows = []
            try:
                for index, image in enumerate(inputs[name]):
                    kwargs = {"light_direction": directions[index : index + 1].clone()} if give_light else {}
                    prediction = prediction_maps(estimator(image[None], **kwargs))
                    if name not in relit:
                        relit[name] = relight_srgb(material)
                    rows.append(evaluate(prediction, material, lpips=lpips, ground_truth_relit=relit[name]))
            except Exception as error:  # one failing material is reported; the others still count
                failed[name] = f"{type(error).__name__}: {error}"
                continue
            rows_by_material[name] = rows
        results.materials[method] = {name: aggregate(rows) for name, rows in rows_by_material.items()}
        all_rows = [row for rows in rows_by_material.values() for row in rows]
        if all_rows:
            results.methods[method] = aggregate(all_rows)
        by_family: dict[str, list[dict[str, float | str]]] = {}
        for name, material in materials:
            if name in rows_by_material:
                by_family.setdefault(material_group(name, material), []).extend(rows_by_material[name])
        results.families[method] = {family: aggregate(rows) for family, rows in by_family.items()}
        if failed:
            results.failed[method] = failed
    return results


def finite_or_none(value: Any) -> Any:
    """For JSON: NaN and infinities become None (recursively through dicts and lists)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: finite_or_none(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_none(item) for item in value]
    return value
