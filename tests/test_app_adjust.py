"""The adjust panel's work, called directly: a result's maps re-adjusted from its source, saved, shown and exported;
its controls set from what a result recorded; Reset."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

gr = pytest.importorskip("gradio")

from app_support import CONTROLS, classic_context, editor_value, estimated_result, texture  # noqa: E402

from chord_pipeline.io.images import load_image  # noqa: E402
from chord_pipeline.materials import Material  # noqa: E402
from chord_pipeline.materials.adjust import adjust_material  # noqa: E402
from chord_pipeline.materials.gltf import load_glb  # noqa: E402
from demo.adjust_panel import (  # noqa: E402
    NEUTRAL,
    NO_PRESET,
    SLIDERS,
    AdjustCache,
    adjust_result,
    adjustment_previews,
    controls_from_settings,
    map_thumbnails,
    reset_values,
    save_adjustment,
    settings_from_controls,
    values_for_result,
)
from demo.files import MATERIAL_DIR, InputError  # noqa: E402
from demo.material_view import MAP_LABELS, preview_lights, result_values, save_adjustment_downloads  # noqa: E402

SIZE = 48


@pytest.fixture
def result(tmp_path):
    """An app context and the folder of one classic estimate in it."""
    context = classic_context(tmp_path)
    return context, estimated_result(context, texture(SIZE, seed=4))


def _sliders(**changes: float) -> list[float]:
    return [changes.get(field, NEUTRAL[field]) for field, *_ in SLIDERS]


def _move(context, cache, folder, *controls):
    """One move of the panel as the page makes it: the preview step, then the save step."""
    path, source, adjusted = adjust_result(context.workspace, cache, folder, *controls)
    assert save_adjustment(context.workspace, cache, folder) == (path, adjusted, None)
    assert save_adjustment(context.workspace, cache, folder) is None  # saved once
    return path, source, adjusted


def test_an_adjustment_is_saved_shown_and_exported(result):
    context, folder = result
    cache = AdjustCache()
    estimated = Material.load(Path(folder) / MATERIAL_DIR)
    path, source, adjusted = _move(
        context, cache, folder, NO_PRESET, False, "all", *_sliders(roughness_level=-0.3), None
    )
    assert torch.equal(source.roughness, estimated.roughness)  # the unadjusted maps, from before
    expected = adjust_material(estimated, roughness_level=-0.3, metalness="all", roughness_range=(0.0, 1.0))
    saved = Material.load(path / MATERIAL_DIR)  # what the view, the glb and the downloads read
    torch.testing.assert_close(saved.roughness, expected.roughness, atol=1 / 255, rtol=0)
    assert torch.equal(saved.metalness, torch.ones_like(saved.metalness))
    assert (path / MATERIAL_DIR / "source").is_dir()
    # The downloads follow: the zip's metalness is all metal.
    values = result_values(path, *CONTROLS, material=adjusted)
    with zipfile.ZipFile(values[7]) as bundle:
        names = bundle.namelist()
    assert any("metal" in name.lower() or "orm" in name.lower() for name in names)
    files = [Path(name).name for name in values[8]]
    assert "normal_directx.png" in files and "normal.png" not in files  # the loose normal says its convention
    # A second change starts from the source again: the offsets do not stack.
    _move(context, cache, folder, NO_PRESET, False, "all", *_sliders(roughness_level=-0.3), None)
    again = Material.load(path / MATERIAL_DIR)
    torch.testing.assert_close(again.roughness, saved.roughness, atol=0, rtol=0)


def test_the_controls_show_what_a_result_recorded_and_reset_goes_back(result):
    context, folder = result
    assert values_for_result(context.workspace, folder)[:3] == [NO_PRESET, False, "estimate"]
    _move(
        context,
        AdjustCache(),
        folder,
        "polished_stone",
        True,
        "none",
        *_sliders(saturation=1.5, roughness_low=0.05, roughness_high=0.3),
        None,
    )
    preset, flip, metalness, *sliders = values_for_result(context.workspace, folder)[: 3 + len(SLIDERS)]
    assert (preset, flip, metalness) == ("polished_stone", True, "none")
    shown = dict(zip((field for field, *_ in SLIDERS), sliders, strict=True))
    assert shown["saturation"] == 1.5 and (shown["roughness_low"], shown["roughness_high"]) == (0.05, 0.3)
    # Reset: neutral controls; applied, the maps are the estimate's again (bit-identical PNGs).
    neutral = reset_values(context.workspace, folder)
    assert neutral[:3] == [NO_PRESET, False, "estimate"]
    assert neutral[3 : 3 + len(SLIDERS)] == _sliders()
    source = Material.load(Path(folder) / MATERIAL_DIR / "source")
    _move(context, AdjustCache(), folder, *neutral[:3], *neutral[3 : 3 + len(SLIDERS)], None)
    back = Material.load(Path(folder) / MATERIAL_DIR)
    for name, tensor in source.maps.items():
        assert torch.equal(getattr(back, name), tensor), name


def test_the_metal_brush_paints_metal_where_painted(result):
    context, folder = result
    image = load_image(Path(folder) / "texture.png")[0]
    brush = editor_value(image, (4, 20, 4, 20))
    _move(context, AdjustCache(), folder, NO_PRESET, False, "none", *_sliders(), brush)
    metal = Material.load(Path(folder) / MATERIAL_DIR).metalness[0]
    assert metal[8:16, 8:16].min() > 0.99 and metal[30:, 30:].max() < 0.01


def test_bad_controls_are_refused_by_name():
    with pytest.raises(InputError, match="Roughness range"):
        settings_from_controls(NO_PRESET, False, "estimate", {**NEUTRAL, "roughness_low": 0.8, "roughness_high": 0.2})
    with pytest.raises(InputError, match="Metalness"):
        settings_from_controls(NO_PRESET, False, "gold", NEUTRAL)


def test_a_preset_shows_its_range_and_metalness_on_the_controls():
    preset, flip, metalness, values = controls_from_settings({"preset": "rusty_metal"})
    assert (preset, flip, metalness) == ("rusty_metal", False, "rust_free")
    assert (values["roughness_low"], values["roughness_high"]) == (0.4, 0.95)
    assert np.isclose(values["saturation"], 1.0)


def test_the_preview_step_shows_the_adjustment_before_it_is_saved(result):
    context, folder = result
    cache = AdjustCache()
    before_maps = (Path(folder) / MATERIAL_DIR / "roughness.png").read_bytes()
    path, source, adjusted = adjust_result(
        context.workspace, cache, folder, NO_PRESET, False, "estimate", *_sliders(roughness_level=0.4), None
    )
    assert (path / MATERIAL_DIR / "roughness.png").read_bytes() == before_maps  # nothing saved yet
    lights = preview_lights(135, 45, "point")
    tiled, relit, (before, after), gallery, glb = adjustment_previews(
        path, source, adjusted, lights, 96, "sphere", MAP_LABELS
    )
    assert load_image(tiled).shape[-2:] == (96, 96) and load_image(after).shape[-2:] == (SIZE, SIZE)
    assert not torch.equal(load_image(before), load_image(after))  # rougher: the relit picture changed
    assert [caption for _, caption in gallery][:2] == ["Base colour", "Normal (DirectX)"]
    # The 3D preview is of the adjusted maps, beside the previews (the result's own .glb follows with the save).
    torch.testing.assert_close(load_glb(glb).roughness, adjusted.roughness, atol=1 / 255, rtol=0)
    assert Path(glb).parent == path / "previews"
    thumbnails = map_thumbnails(path, adjusted, MAP_LABELS, side=16)
    assert load_image(thumbnails[3][0]).shape[-2:] == (16, 16)


def test_the_save_step_saves_the_maps_and_makes_the_downloads_of_the_adjustment(result):
    context, folder = result
    cache = AdjustCache()
    _, _, adjusted = adjust_result(
        context.workspace, cache, folder, NO_PRESET, False, "all", *_sliders(roughness_level=0.4), None
    )
    gallery, archive, files = save_adjustment_downloads(context.workspace, cache, folder, *CONTROLS[3:])
    saved = Material.load(Path(folder) / MATERIAL_DIR)
    torch.testing.assert_close(saved.roughness, adjusted.roughness, atol=1 / 255, rtol=0)
    assert [caption for _, caption in gallery][:2] == ["Base colour", "Normal (DirectX)"]
    glb = next(name for name in files if name.endswith(".glb"))
    assert torch.equal(load_glb(glb).metalness, torch.ones_like(load_glb(glb).metalness))  # of the adjusted maps
    assert zipfile.is_zipfile(archive) and Path(archive).parent == Path(folder) / "exports"
    assert save_adjustment_downloads(context.workspace, cache, folder, *CONTROLS[3:]) is None  # saved once
