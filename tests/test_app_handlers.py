"""The app's handlers, called directly: classic and tiny-SDXL backends, bad input, file access, cancellation."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest
import torch

gr = pytest.importorskip("gradio")

from app_support import CONTROLS, StandInView, classic_context, editor_value, texture, tiny_context, upload  # noqa: E402

from chord_pipeline.data.rendering import render_training_image  # noqa: E402
from chord_pipeline.io.images import load_image  # noqa: E402
from chord_pipeline.materials import MAP_NAMES, Material  # noqa: E402
from chord_pipeline.models.tiny_models import SIZE  # noqa: E402
from chord_pipeline.physics.render import Lights  # noqa: E402
from demo import edit, estimate, image_to_material, structure, text_to_material  # noqa: E402
from demo.context import Cancelled, CancelToken  # noqa: E402
from demo.files import InputError, mask_from_editor  # noqa: E402
from demo.material_view import (  # noqa: E402
    MATERIAL_DIR,
    glb_file,
    preview_lights,
    publish_material,
    render_preview,
    result_values,
)
from demo.models import ModelUnavailable  # noqa: E402
from demo.settings import Settings, SettingsError  # noqa: E402


@pytest.fixture
def classic(tmp_path):
    return classic_context(tmp_path)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return tiny_context(tmp_path_factory.mktemp("tiny"))


def _root(context) -> Path:
    return context.settings.workdir.parent


# --- Estimate --------------------------------------------------------------------------------------------------


def test_estimate_with_the_classic_backend(classic):
    image = texture(48, seed=1)
    material, note, shown = estimate.estimate_material(
        classic, upload(_root(classic), "t.png", image), 0, CancelToken()
    )
    assert isinstance(material, Material) and material.size == (48, 48)
    assert "Classic estimator, the offline default" in note
    torch.testing.assert_close(shown[0], image, atol=1 / 255, rtol=0)
    assert material.metadata["source"] == "t.png"


def test_the_processing_note_says_not_upsampled_only_above_the_images_size(classic):
    estimator = classic.models.estimator()
    image = torch.zeros(3, 64, 48)
    assert estimate.processing_note(estimator, 0, image) == "native (64 px)"
    assert estimate.processing_note(estimator, 64, image) == "64 px (longer side)"
    assert "above the image's size" in estimate.processing_note(estimator, 128, image)
    assert estimate.processing_note(estimator, 32, image) == "32 px (longer side)"


def test_job_publishes_everything_the_view_shows(classic):
    path = upload(_root(classic), "t.png", texture(32))
    values = classic.jobs.run(
        "estimate",
        lambda token, progress: estimate.estimate_material(classic, path, 0, token),
        StandInView(),
        CONTROLS,
        None,
    )
    folder, note, shown, gallery, tiled, relit, model3d, archive, files = values
    folder = Path(folder)
    assert folder.parent == classic.workspace.results and "Classic" in note
    assert [caption for _, caption in gallery] == [
        "Base colour",
        "Normal (DirectX)",
        "Height (16-bit)",
        "Roughness",
        "Metalness",
        "AO (computed)",  # shown because the material has one
    ]
    assert all(Path(image).is_file() for image, _ in gallery) and Path(shown).is_file()
    assert load_image(tiled).shape[-2:] == (96, 96) and load_image(relit).shape[-2:] == (32, 32)
    assert Path(model3d).name == "sphere.glb" and Path(model3d).is_file()
    with zipfile.ZipFile(archive) as bundle:
        names = bundle.namelist()
    assert any(name.endswith(".glb") for name in names) and any("normal" in name.lower() for name in names)
    stems = {Path(name).stem for name in files}
    assert stems >= (set(MAP_NAMES[:5]) - {"normal"}) | {"normal_directx", "sphere"}  # the normal says its convention
    assert Material.load(folder / MATERIAL_DIR).size == (32, 32)


def test_relight_changes_with_the_light():
    material = Material(**{k: v for k, v in _flat_material().items()})
    left, _ = render_preview(material, 180.0, 30.0, "directional")
    right, _ = render_preview(material, 0.0, 30.0, "directional")
    # The bump's left flank faces a light from the left (azimuth 180), the right flank one from the right.
    assert left[:, :, 8].mean() > right[:, :, 8].mean() and right[:, :, -9].mean() > left[:, :, -9].mean()
    point, _ = render_preview(material, 135.0, 45.0, "point")
    assert bool(preview_lights(135.0, 45.0, "point").is_point.all()) and point.shape == left.shape
    with pytest.raises(InputError, match="Light type"):
        preview_lights(0, 45, "spot")


def _flat_material() -> dict[str, torch.Tensor]:
    from chord_pipeline.physics.height import height_to_normal

    cols = torch.linspace(0, 1, 32)
    height = torch.exp(-((cols - 0.5) ** 2) / 0.02).expand(32, 32)
    return {
        "basecolor": torch.full((3, 32, 32), 0.6),
        "normal": height_to_normal(height[None, None], strength=8.0)[0],
        "height": height[None],
        "roughness": torch.full((1, 32, 32), 0.5),
        "metalness": torch.zeros(1, 32, 32),
    }


# --- bad input, file access --------------------------------------------------------------------------------------


def test_files_outside_the_app_folders_are_refused(classic, tmp_path):
    outside = tmp_path / "secret.png"
    outside.write_bytes(Path(upload(_root(classic), "t.png", texture(16))).read_bytes())
    for path in (outside, Path(__file__), Path("/etc/passwd"), classic.workspace.results / ".." / ".." / "secret.png"):
        with pytest.raises(InputError, match="cannot be read through the app"):
            classic.workspace.load_image(str(path), "Texture")


def test_non_images_and_oversized_images_get_clear_messages(classic):
    root = _root(classic)
    (root / "uploads").mkdir(parents=True, exist_ok=True)
    (root / "uploads" / "notes.png").write_text("not an image")
    with pytest.raises(InputError, match="Texture: this file is not an image"):
        classic.workspace.load_image(str(root / "uploads" / "notes.png"), "Texture")
    big = upload(root, "big.png", torch.rand(3, 8, 300))
    with pytest.raises(InputError, match="largest side allowed here is 256 px"):
        classic.workspace.load_image(big, "Texture")  # the other tabs refuse it
    # Estimate works on it downscaled to the largest side shown, and says so (up to 4x as large is decoded).
    material, note, shown = estimate.estimate_material(classic, big, 0, CancelToken())
    assert material.size == (8, 256) and "downscaled from 300x8" in note  # 6.8 rows: at least MIN_TEXTURE_SIDE
    huge = upload(root, "huge.png", torch.rand(3, 8, 1100))
    with pytest.raises(InputError, match="largest side allowed here is 1024 px"):
        estimate.estimate_material(classic, huge, 0, CancelToken())
    with pytest.raises(InputError, match="please upload an image"):
        estimate.estimate_material(classic, None, 0, CancelToken())


def test_job_errors_become_ui_messages_and_leave_no_result(classic):
    def bad(token, progress):
        raise InputError("Texture: nope")

    with pytest.raises(gr.Error, match="Texture: nope"):
        classic.jobs.run("estimate", bad, StandInView(), CONTROLS, None)

    def broken(token, progress):
        return Material(**_flat_material()), "note", "not a tensor"

    with pytest.raises(gr.Error, match="The job failed"):
        classic.jobs.run("estimate", broken, StandInView(), CONTROLS, None)
    assert classic.workspace.result_folders() == []


def test_an_expired_result_is_reported(classic):
    with pytest.raises(InputError, match="There is no material yet"):
        classic.workspace.check_result(None)
    with pytest.raises(InputError, match="expired"):
        classic.workspace.check_result(str(classic.workspace.results / "gone"))
    with pytest.raises(InputError, match="expired"):
        classic.workspace.check_result(str(classic.workspace.examples))


def test_results_are_bounded_in_number_and_age(tmp_path):
    import os
    import time

    context = classic_context(tmp_path, max_results=3)
    folders = []
    for age in (5, 4, 3, 2, 1):
        folders.append(context.workspace.new_result("x"))
        # Folders made within one tick of the file system's clock (a few ms) share an mtime, the age the workspace
        # orders them by: date each a second apart, so that the oldest is the first made, however fast this runs.
        os.utime(folders[-1], (time.time() - age, time.time() - age))
    assert context.workspace.result_folders() == folders[-3:]
    context = classic_context(tmp_path / "ttl", result_ttl=1)
    old = context.workspace.new_result("x")
    os.utime(old, (0, 0))
    assert context.workspace.prune() == 1 and not old.exists()


# --- cancellation ------------------------------------------------------------------------------------------------


def test_cancel_stops_the_job_and_saves_nothing(classic):
    class Request:
        session_hash = "abc"

    def work(token, progress):
        message = classic.jobs.cancel(Request())  # the Cancel button, mid-job
        assert message.startswith("**Cancelled** the estimate after ") and "nothing was saved" in message
        token.check()
        raise AssertionError("not reached")

    values = classic.jobs.run("estimate", work, StandInView(), CONTROLS, Request())
    assert values[1].startswith("**Cancelled.**") and classic.workspace.result_folders() == []
    assert classic.jobs.cancel(Request()).startswith("The job had already finished")


def test_cancel_after_the_result_says_it_is_shown(classic, monkeypatch):
    """Cancel pressed as a job returns its result comes too late to stop it: the note says the result is shown (not
    that Cancel hid it); long after, or for a tab whose last job returned nothing, it says nothing was running."""
    import demo.context

    class Request:
        session_hash = "late"

    path = upload(_root(classic), "t.png", texture(32))

    def work(token, progress):
        return estimate.estimate_material(classic, path, 0, token)

    classic.jobs.run("estimate", work, StandInView(), CONTROLS, Request())
    monkeypatch.setattr(demo.context, "RECENT_RESULT_SECONDS", float("inf"))
    assert "its result is shown, nothing stopped" in classic.jobs.cancel(Request(), "estimate")
    assert "nothing was running in this tab" in classic.jobs.cancel(Request(), "text")  # no result in that tab
    monkeypatch.setattr(demo.context, "RECENT_RESULT_SECONDS", 0.0)
    assert "nothing was running in this tab" in classic.jobs.cancel(Request(), "estimate")


def test_cancel_stops_its_own_tabs_job_only(classic):
    """Jobs are tracked by their own id: with an estimate and a text job of one session running at once, the Text
    tab's Cancel stops the text job and leaves the estimate running."""
    import threading

    class Request:
        session_hash = "two-tabs"

    estimate_running, release = threading.Event(), threading.Event()
    outcome = {}

    def estimate_work(token, progress):
        estimate_running.set()
        release.wait(10)
        outcome["estimate cancelled"] = token.cancelled
        raise RuntimeError("stop here")  # the test needs no material

    def text_work(token, progress):
        estimate_running.wait(10)
        assert [job.kind for job in classic.jobs.running(Request())] == ["estimate", "text"]
        message = classic.jobs.cancel(Request(), "text")
        assert message.startswith("**Cancelled** the text-to-material job")
        release.set()
        token.check()

    thread = threading.Thread(
        target=lambda: pytest.raises(
            gr.Error, classic.jobs.run, "estimate", estimate_work, StandInView(), CONTROLS, Request()
        )
    )
    thread.start()
    values = classic.jobs.run("text", text_work, StandInView(), CONTROLS, Request())
    thread.join(20)
    assert values[1].startswith("**Cancelled.**") and outcome == {"estimate cancelled": False}
    assert classic.jobs.running(Request()) == []


@pytest.mark.parametrize(
    "failure",
    [InputError("Texture: bad"), ModelUnavailable("SDXL is missing"), torch.cuda.OutOfMemoryError(), KeyError("x")],
    ids=lambda error: type(error).__name__,
)
def test_a_failed_job_removes_what_it_had_written(classic, failure):
    class Failing(StandInView):
        @staticmethod
        def show(folder, *args, **kwargs):
            assert any(folder.iterdir())  # the maps were written when the failure came
            raise failure

    def work(token, progress):
        return Material(**_flat_material()), "note", torch.rand(1, 3, 32, 32)

    with pytest.raises(gr.Error):
        classic.jobs.run("estimate", work, Failing(), CONTROLS, None)
    assert classic.workspace.result_folders() == []


def test_cancel_interrupts_a_diffusers_loop(tiny):
    token = CancelToken()
    steps = []

    def count(pipe, step, timestep, kwargs):
        steps.append(step)
        token.cancel()
        return token.diffusers_callback()(pipe, step, timestep, kwargs)

    generator = tiny.models.generator()
    generator.generate_texture("oak", num_inference_steps=6, height=SIZE, width=SIZE, callback_on_step_end=count)
    assert steps == [0]  # the loop skipped every later step
    assert token.cancelled
    with pytest.raises(Cancelled):
        token.check()


# --- Text to Material --------------------------------------------------------------------------------------------


def test_text_offline_fallback_is_procedural_and_labelled(classic):
    material, note, shown = text_to_material.text_to_material(
        classic, "old red brick wall", "Procedural (offline)", "", -1, 2, 5.0, CancelToken()
    )
    assert material.metadata["family"] == "bricks" and material.metadata["params"]["brick_color"] == "red"
    assert note.startswith("**Offline fallback: procedural material**") and shown.shape == (3, SIZE, SIZE)


def test_text_without_sdxl_explains_what_is_needed(classic):
    with pytest.raises(ModelUnavailable, match="CHORD_SDXL_MODEL"):
        text_to_material.text_to_material(classic, "oak", "SDXL + Chord", "", -1, 2, 5.0, CancelToken())
    with pytest.raises(InputError, match="Prompt"):
        text_to_material.text_to_material(classic, "  ", "SDXL + Chord", "", -1, 2, 5.0, CancelToken())
    with pytest.raises(InputError, match="Seed"):
        text_to_material.text_to_material(classic, "oak", "SDXL + Chord", "", 2**40, 2, 5.0, CancelToken())


def test_text_with_tiny_sdxl(tiny):
    material, note, shown = text_to_material.text_to_material(
        tiny, "oak planks", "SDXL + Chord", "", 7, 2, 5.0, CancelToken()
    )
    assert material.size == (SIZE, SIZE) and material.metadata["seed"] == 7
    assert note.startswith("**Generated material**") and shown.shape == (3, SIZE, SIZE)


# --- Image to Material, Structure -------------------------------------------------------------------------------


def test_image_variation_with_tiny_sdxl(tiny):
    reference = upload(_root(tiny), "ref.png", texture(SIZE, seed=2))
    material, note, _ = image_to_material.image_to_material(
        tiny, reference, "oak", image_to_material.BACKENDS[0], image_to_material.MODES[0], 0.5, 3, 2, CancelToken()
    )
    assert material.metadata["mode"] == "img2img" and "Variation" in note


def test_image_style_needs_the_ip_adapter(tiny):
    reference = upload(_root(tiny), "ref.png", texture(SIZE, seed=2))
    with pytest.raises(ModelUnavailable, match="CHORD_IP_ADAPTER"):
        image_to_material.image_to_material(
            tiny, reference, "oak", image_to_material.BACKENDS[0], image_to_material.MODES[1], 0.5, 3, 2, CancelToken()
        )
    with pytest.raises(InputError, match="Strength"):
        image_to_material.image_to_material(
            tiny, reference, "oak", image_to_material.BACKENDS[0], image_to_material.MODES[0], 0.0, 3, 2, CancelToken()
        )


def test_estimate_shows_the_image_it_estimated(classic):
    """With "make tileable" ticked, an input that does not tile is made tileable once and the texture shown is that
    image (what the maps come from), not the upload; unticked, the upload itself."""
    from chord_pipeline.materials.preview import seam_score

    ramp = torch.linspace(0, 1, 64)
    photo = torch.stack([ramp[None, :].expand(64, 64), ramp[:, None].expand(64, 64), texture(64, seed=8)[2]])
    path = upload(_root(classic), "wall.png", photo)  # a gradient: its wrap-around edges step hard
    material, note, shown = estimate.estimate_job(classic, path, 0, True, CancelToken())
    assert material.metadata["tiling"]["made_tileable"] and material.metadata["options"]["make_tileable"]
    assert seam_score(photo[None]).item() > 2 and seam_score(shown.reshape(1, 3, 64, 64)).item() < 1.5
    material, note, shown = estimate.estimate_job(classic, path, 0, False, CancelToken())
    assert not material.metadata["tiling"]["made_tileable"] and not material.tileable
    torch.testing.assert_close(shown.reshape(3, 64, 64), photo, atol=1 / 255, rtol=0)  # the upload (8-bit PNG)


def test_image_offline_makes_the_reference_tileable_and_estimates_it(classic, monkeypatch):
    from chord_pipeline.materials import tiling
    from chord_pipeline.materials.preview import seam_score

    made = []
    original = tiling._tileable_batch
    monkeypatch.setattr(tiling, "_tileable_batch", lambda *args: made.append(1) or original(*args))
    ramp = torch.linspace(0, 1, 64)
    photo = torch.stack([ramp[None, :].expand(64, 64), ramp[:, None].expand(64, 64), texture(64, seed=8)[2]])
    reference = upload(_root(classic), "wall.png", photo)  # a gradient: its wrap-around edges step hard
    material, note, shown = image_to_material.image_to_material(
        classic, reference, "", image_to_material.BACKENDS[1], image_to_material.MODES[0], 0.5, -1, 2, CancelToken()
    )
    assert material.metadata["tiling"]["made_tileable"] and material.tileable
    assert "made tileable" in note and "Classic estimator" in note
    shown = shown.reshape(1, 3, 64, 64)
    assert seam_score(photo[None]).item() > 2 and seam_score(shown).item() < 1.5  # what was estimated tiles
    assert len(made) == 1  # made tileable once, and the image shown is the one estimated


def test_image_tab_describes_only_what_it_offers(classic, tiny):
    for context, intro, absent in (
        (classic, image_to_material.INTRO_OFFLINE, "Variation"),  # SDXL's controls are hidden: not described
        (tiny, image_to_material.INTRO, "made tileable and estimated"),
    ):
        with gr.Blocks() as tab:
            image_to_material.build(context)
        texts = [block.value or "" for block in tab.blocks.values() if isinstance(block, gr.Markdown)]
        assert intro in texts and not any(absent in text for text in texts)
        strength = [block for block in tab.blocks.values() if getattr(block, "label", None) == "Strength"]
        assert [block.visible for block in strength] == [context is tiny]


def test_structure_preview_works_offline_and_generation_uses_the_controlnet(classic, tiny):
    source = upload(_root(classic), "layout.png", texture(64, seed=4))
    control = load_image(structure.preview_control(classic, source, "edges"))
    assert control.shape[-2:] == (SIZE, SIZE)
    sdxl = structure.BACKENDS[0]
    with pytest.raises(ModelUnavailable, match="CHORD_SDXL_MODEL"):
        structure.structure_to_material(classic, source, "depth", "stone", sdxl, 0.8, 1, 2, CancelToken())
    source = upload(_root(tiny), "layout.png", texture(64, seed=4))
    material, note, _ = structure.structure_to_material(
        tiny, source, "lineart", "stone", sdxl, 0.8, 1, 2, CancelToken()
    )
    assert material.metadata["mode"] == "controlnet" and "lineart" in note
    with pytest.raises(InputError, match="Control type"):
        structure.make_control(tiny, source, "normals", SIZE)


def test_structure_offline_builds_the_material_from_the_control_map(classic):
    source = upload(_root(classic), "layout.png", texture(64, seed=4))
    material, note, shown = structure.structure_to_material(
        classic, source, "depth", "clean steel", structure.BACKENDS[1], 0.8, 1, 2, CancelToken()
    )
    control = structure.make_control(classic, source, "depth", SIZE)
    # The texture is the material under Chord's light, as Text to Material's offline one (not the control map).
    assert material.size == (SIZE, SIZE) and not torch.equal(shown, control[0])
    assert torch.equal(shown, render_training_image(material, Lights.directional())[0][0])
    correlation = torch.corrcoef(torch.stack([material.height.flatten(), control[0, 0].flatten()]))[0, 1]
    assert correlation > 0.5 and material.metalness.mean() > 0.5  # the depth is the height; steel is metal
    assert "depth map" in note and "metal_plates" in note


def test_offline_notes_give_the_size_without_sdxls_reason(tmp_path):
    models = classic_context(tmp_path, generation_size=None).models  # a CPU's default: 512
    assert models.generation_size == 512
    assert "SDXL" in models.size_note() and "SDXL" not in models.size_note(sdxl=False)
    assert models.size_note(sdxl=False).startswith("512x512")


# --- Edit ----------------------------------------------------------------------------------------------------------


def test_editor_mask_checks():
    image = texture(SIZE)
    mask = mask_from_editor(editor_value(image, (4, 12, 8, 20)), (SIZE, SIZE))
    assert mask.sum() == 8 * 12
    with pytest.raises(InputError, match="paint the region"):
        mask_from_editor(editor_value(image, None), (SIZE, SIZE))
    with pytest.raises(InputError, match="does not match|but the texture is"):
        mask_from_editor(editor_value(texture(16), (0, 4, 0, 4)), (SIZE, SIZE))


def test_offline_edit_keeps_every_map_outside_the_mask(classic):
    image = texture(SIZE, seed=5)
    value = editor_value(image, (8, 20, 8, 20))
    original, _, _ = estimate.estimate_material(classic, upload(_root(classic), "t.png", image), 0, CancelToken())
    material, note, shown = edit.edit_region(
        classic, value, "rusty steel", "Procedural (offline)", 2.0, 1, 2, CancelToken()
    )
    assert "Offline fallback" in note and shown.shape == (3, SIZE, SIZE)
    from chord_pipeline.pipelines.generation.editing import feather_mask

    far = feather_mask(mask_from_editor(value, (SIZE, SIZE)), 2.0, size=(SIZE, SIZE))[0, 0] == 0
    assert far.float().mean() > 0.2  # beyond the feathered edge
    for name in ("basecolor", "roughness", "metalness", "normal"):
        before, after = getattr(original, name), getattr(material, name)
        assert torch.equal(before[:, far], after[:, far]), name
        assert not torch.equal(before[:, 12:16, 12:16], after[:, 12:16, 12:16]), name


def test_edit_with_tiny_sdxl_and_bad_masks(tiny):
    image = texture(SIZE, seed=6)
    material, note, _ = edit.edit_region(
        tiny, editor_value(image, (8, 20, 8, 20)), "moss", edit.BACKENDS[0], 2.0, 1, 2, CancelToken()
    )
    assert material.size == (SIZE, SIZE) and note.startswith("**Edited material**")
    with pytest.raises(InputError, match="upload the texture"):
        edit.edit_region(tiny, None, "moss", edit.BACKENDS[0], 2.0, 1, 2, CancelToken())
    odd = editor_value(texture(36), (0, 8, 0, 8))
    with pytest.raises(InputError, match="multiples of 8"):
        edit.edit_region(tiny, odd, "moss", edit.BACKENDS[0], 2.0, 1, 2, CancelToken())


# --- settings, models -------------------------------------------------------------------------------------------


def test_settings_from_the_environment(tmp_path):
    settings = Settings.from_env(
        {"CHORD_MAX_RESOLUTION": "1024", "HF_HUB_OFFLINE": "1", "CHORD_WORKDIR": str(tmp_path), "CHORD_DTYPE": "fp16"}
    )
    assert settings.max_resolution == 1024 and settings.allow_downloads is False and settings.dtype == "fp16"
    assert settings.workdir == tmp_path.resolve() and settings.results_dir == tmp_path.resolve() / "results"
    for env, name in (
        ({"CHORD_MAX_RESOLUTION": "big"}, "CHORD_MAX_RESOLUTION"),
        ({"CHORD_QUEUE_SIZE": "0"}, "CHORD_QUEUE_SIZE"),
        ({"CHORD_ESTIMATOR": "magic"}, "CHORD_ESTIMATOR"),
        ({"CHORD_ALLOW_DOWNLOADS": "maybe"}, "CHORD_ALLOW_DOWNLOADS"),
    ):
        with pytest.raises(SettingsError, match=name):
            Settings.from_env(env)


def test_model_manager_offline(tmp_path):
    from demo.models import ModelManager

    settings = Settings.from_env({}, workdir=tmp_path, allow_downloads=False, checkpoint=str(tmp_path / "none"))
    manager = ModelManager(settings)
    assert not manager.chord_weights_available() and not manager.sdxl_available()
    assert "offline default" in manager.estimator_label() and "not available" in manager.generation_label()
    manager.estimator()
    assert "offline default" in manager.estimator_label() and "no Chord weights" in manager.estimator_label()
    # How to add SDXL is said in the Models panel, not in every tab.
    assert "CHORD_SDXL_MODEL" in manager.status_markdown() and "CHORD_SDXL_MODEL" not in manager.generation_label()
    estimator = manager.estimator()
    assert estimator.model["name"] == "classic" and manager.estimator() is estimator  # loaded once
    with pytest.raises(ModelUnavailable, match="CHORD_SDXL_MODEL"):
        manager.generator()
    strict = ModelManager(
        Settings.from_env(
            {}, workdir=tmp_path, allow_downloads=False, estimator="chord", checkpoint=str(tmp_path / "none")
        )
    )
    with pytest.raises(ModelUnavailable, match="CHORD_CHECKPOINT"):
        strict.estimator()


def test_generator_is_shared_between_modes(tiny):
    generator = tiny.models.generator()
    with_controlnet = tiny.models.generator(controlnet="edges")
    assert with_controlnet is generator
    assert generator.pipeline_for("controlnet").unet is generator.base.unet
    assert generator.pipeline_for("inpaint").unet is generator.base.unet


def test_publish_writes_the_result_and_the_view_makes_the_rest_on_demand(classic):
    folder = classic.workspace.new_result("x")
    material = Material(**_flat_material())
    publish_material(material, folder, "note", torch.rand(1, 3, 32, 32))
    assert {path.name for path in folder.iterdir()} == {"texture.png", MATERIAL_DIR, "note.md"}
    values = result_values(folder, *CONTROLS[:3], "plane", "unity", "16-bit", material=material)
    assert Path(values[6]).name == "plane.glb" and values[-1][-1] == values[6]
    assert Path(values[7]).name.endswith("_unity_16bit.zip")
    assert not (folder / "sphere.glb").exists()
    assert Path(glb_file(folder, material, "sphere")).is_file()
    with pytest.raises(InputError, match="Preview shape"):
        glb_file(folder, material, "cube")


# --- uploads, models, ZeroGPU -------------------------------------------------------------------------------------


def test_upload_messages_name_the_input_never_the_server_path(classic):
    from demo.files import NOT_AN_IMAGE, check_upload_file, upload_limits

    one_pixel = Path(upload(_root(classic), "one_pixel.png", torch.rand(3, 1, 1)))
    expected = "Texture: the image is 1x1 pixels; it must be at least 8 px on each side."
    assert check_upload_file(one_pixel, "Texture", classic.settings) == expected
    with pytest.raises(InputError) as raised:
        classic.workspace.load_image(str(one_pixel), "Texture")
    assert str(raised.value) == expected and str(one_pixel.parent) not in str(raised.value)
    fake = one_pixel.with_name("notes.png")
    fake.write_text("not an image")
    assert check_upload_file(fake, "Texture", classic.settings) == f"Texture: {NOT_AN_IMAGE}"
    assert check_upload_file(Path(upload(_root(classic), "ok.png", texture(32))), "Texture", classic.settings) is None
    assert upload_limits(classic.settings).endswith("up to 256 px a side and 64 MB")


def test_exr_uploads_are_checked_like_the_others(classic):
    """An EXR's size is read from its header too (`probe_image`): before, any EXR passed the upload check."""
    from demo.files import NOT_AN_IMAGE, check_upload_file

    large = Path(upload(_root(classic), "large.exr", torch.rand(3, 8, 300)))
    assert "the largest side allowed here is 256 px" in check_upload_file(large, "Texture", classic.settings)
    assert (
        check_upload_file(Path(upload(_root(classic), "ok.exr", torch.rand(3, 32, 32))), "Texture", classic.settings)
        is None
    )
    fake = large.with_name("fake.exr")
    fake.write_bytes(b"\x76\x2f\x31\x01" + bytes(16))
    assert check_upload_file(fake, "Texture", classic.settings) == f"Texture: {NOT_AN_IMAGE}"


def test_model_manager_with_the_hub_unreachable(tmp_path, monkeypatch, closed_hub):
    """Behind a firewall (downloads allowed, no HF_HUB_OFFLINE) every model reads as unavailable after one short
    probe, the backends fall back, and nothing waits on download retries."""
    import huggingface_hub

    from demo.models import ModelManager

    monkeypatch.setattr(huggingface_hub, "hf_hub_download", None)  # any download attempt would fail loudly
    settings = Settings.from_env({}, workdir=tmp_path, allow_downloads=True, estimator="auto")
    manager = ModelManager(settings)
    status = manager.recheck()
    assert "did not answer" in manager.availability("sdxl").reason and "**SDXL**: unavailable" in status
    assert not manager.generation_ready() and not manager.generation_ready(controlnet="depth")
    assert "CHORD_SDXL_MODEL" in manager.status_markdown() and "not available" in manager.generation_label()
    before = manager.estimator_label()
    estimator = manager.estimator()
    assert estimator.name == "classic" and "did not answer" in estimator.why
    # Loading changes nothing in the line: the reason is still given.
    assert manager.estimator_label() == before
    assert before.startswith("Classic estimator, the offline default") and "did not answer" in before


@pytest.mark.slow  # builds the whole app twice
def test_zerogpu_wraps_the_gpu_jobs_only_where_spaces_is_there(tmp_path, monkeypatch):
    import sys
    import types

    import app as chord_app

    wrapped: list[str] = []

    def gpu(duration=None):
        def decorate(function):
            wrapped.append(function.__name__)
            return function

        return decorate

    monkeypatch.setitem(sys.modules, "spaces", types.SimpleNamespace(GPU=gpu))
    monkeypatch.setenv("SPACES_ZERO_GPU", "true")
    context = classic_context(tmp_path / "zero")
    preloaded = []
    monkeypatch.setattr(context.models, "preload", lambda: preloaded.append(True))
    chord_app.create_app(context)
    jobs = ["text_to_material", "image_to_material", "structure_to_material", "edit_region", "estimate_job"]
    assert sorted(wrapped) == sorted(jobs) and preloaded == [True]
    wrapped.clear()
    monkeypatch.setitem(sys.modules, "spaces", None)  # `import spaces` raises ImportError
    context = classic_context(tmp_path / "plain")
    monkeypatch.setattr(context.models, "preload", lambda: preloaded.append(False))
    chord_app.create_app(context)
    assert wrapped == [] and preloaded == [True]
