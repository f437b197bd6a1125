"""Tests of the estimator's training (`chord_pipeline.training`, issue 7).

- The losses of paper eq. 9 and of the pre-training phase, term by term; the VGG-16 of the perceptual terms (its
  layout, loading from safetensors only, the message when its weights are missing).
- Initialisation: SD 2.x blocks copied into the LEGO parts (each target then computes the stock UNet exactly).
- The training chain is the inference chain: the same outputs as `ChordPipeline.run_chain`, gradients routed as
  documented, gradient checkpointing exact.
- The script: a few hundred CPU steps of a tiny model on procedural materials lower the loss and raise held-out PSNR;
  checkpoints are pipelines, pruned to the limit, and resume bit for bit; two accelerate processes end with identical
  weights; pre-training trains the `noise` input; `chord train` exit codes.

Everything runs on tiny random models at 32 px, on one intra-op thread (`benchmarks/bench_training.py` times the
smoke run's steps).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch
from concurrency import free_port
from safetensors.torch import load_file, save_file
from training_support import SIZE, SMOKE_STEPS, TINY_ARGS, smoke_args, straight_and_resumed

from chord_pipeline.cli import main as cli_main
from chord_pipeline.data import ProceduralMaterialDataset
from chord_pipeline.models.lego_unet import INPUT_KINDS, TARGETS
from chord_pipeline.pipelines.chord import ChordPipeline
from chord_pipeline.training.chain import DiffusionPretraining, SingleStepChain, chain_maps, target_images
from chord_pipeline.training.initialization import (
    TINY_MODEL_CONFIG,
    chord_scheduler,
    lego_unet_from_stable_diffusion,
    load_stable_diffusion_components,
    random_components,
    read_model_config,
)
from chord_pipeline.training.losses import (
    LOSS_MAPS,
    LossWeights,
    normal_cosine_loss,
    random_loss_lights,
    render_for_loss,
    single_step_loss,
    v_prediction_loss,
)
from chord_pipeline.training.perceptual import (
    PERCEPTUAL_LAYERS,
    VGG16_WEIGHTS_ENV,
    PerceptualLoss,
    PerceptualWeightsUnavailable,
    VGG16Features,
    load_vgg16_features,
)
from chord_pipeline.training.train_chord import (
    build_validation_materials,
    checkpoint_folders,
    main,
    parse_args,
    prune_checkpoints,
)

pytestmark = pytest.mark.usefixtures("one_thread")


def _batch(size: int = SIZE, count: int = 2, seed: int = 0) -> dict[str, torch.Tensor]:
    dataset = ProceduralMaterialDataset(count, size=size, seed=seed)
    return torch.utils.data.default_collate([dataset[index] for index in range(count)])


def _truth(batch) -> dict[str, torch.Tensor]:
    return {name: batch[name] for name in LOSS_MAPS}


def _state(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {key: value.detach().clone() for key, value in module.state_dict().items()}


def _random_vgg_file(path: Path, prefix: str = "", seed: int = 0) -> dict[str, torch.Tensor]:
    """A random VGG-16 state dict in torchvision's layout (features and classifier) written as safetensors."""
    torch.manual_seed(seed)
    features = VGG16Features().features.state_dict()
    state = {f"{prefix}features.{key}": value.clone() for key, value in features.items()}
    state[f"{prefix}classifier.0.weight"] = torch.randn(8, 4)  # ignored by the loader
    save_file(state, str(path))
    return features


@pytest.fixture
def no_vgg16(offline_hub, monkeypatch):
    """No network and an empty hub cache (`offline_hub`); no VGG-16 file configured."""
    monkeypatch.delenv(VGG16_WEIGHTS_ENV, raising=False)


@pytest.fixture(scope="module")
def tiny():
    """Random tiny components and a pipeline around them (seamless padding, as training uses by default)."""
    unet, vae, scheduler = random_components("tiny", seed=0)
    pipe = ChordPipeline(unet=unet, vae=vae, scheduler=scheduler, padding="seamless")
    pipe.set_progress_bar_config(disable=True)
    return pipe


# ---------------------------------------------------------------------------------------------------------- losses


def test_normal_cosine_loss_reads_directions():
    """`1 - n_hat . n`: 0 for the same direction (whatever the encoded length), 1 at 90 degrees, 2 opposite."""
    up = torch.tensor([0.5, 0.5, 1.0]).view(1, 3, 1, 1).expand(1, 3, 4, 4)
    shorter_up = torch.tensor([0.5, 0.5, 0.8]).view(1, 3, 1, 1).expand(1, 3, 4, 4)
    right = torch.tensor([1.0, 0.5, 0.5]).view(1, 3, 1, 1).expand(1, 3, 4, 4)
    down = torch.tensor([0.5, 0.5, 0.0]).view(1, 3, 1, 1).expand(1, 3, 4, 4)
    assert normal_cosine_loss(shorter_up, up).item() == pytest.approx(0.0, abs=1e-6)
    assert normal_cosine_loss(right, up).item() == pytest.approx(1.0, abs=1e-6)
    assert normal_cosine_loss(down, up).item() == pytest.approx(2.0, abs=1e-6)
    with pytest.raises(ValueError, match="prediction"):
        normal_cosine_loss(up[:, :2], up[:, :2])


def test_single_step_loss_terms_switch_off_and_vanish_at_the_truth():
    """Every term is zero at the ground truth; a weight of 0 removes a term; each term sees what it should."""
    truth = _truth(_batch(16, count=1))
    lights = random_loss_lights(8, torch.Generator().manual_seed(0))
    all_on = LossWeights(perceptual=0.0, render_perceptual=0.0)
    total, terms = single_step_loss(truth, truth, all_on, lights)
    assert set(terms) == {"pixel", "normal", "render"}
    assert total.item() == pytest.approx(0.0, abs=1e-6)

    rougher = dict(truth, roughness=(truth["roughness"] + 0.3).clamp(0, 1))
    _, terms = single_step_loss(rougher, truth, all_on, lights)
    assert terms["pixel"] > 0.05 and terms["render"] > 0 and terms["normal"].item() == pytest.approx(0.0, abs=1e-6)
    tilted = dict(truth, normal=torch.cat([truth["normal"][:, :1] * 0 + 0.9, truth["normal"][:, 1:]], dim=1))
    _, terms = single_step_loss(tilted, truth, all_on, lights)
    assert terms["normal"] > 0.01 and terms["pixel"].item() == 0.0

    pixel_only = LossWeights(normal=0.0, perceptual=0.0, render=0.0, render_perceptual=0.0)
    total, terms = single_step_loss(rougher, truth, pixel_only)  # no lights needed without render terms
    assert set(terms) == {"pixel"} and total.item() == pytest.approx(terms["pixel"].item())
    with pytest.raises(ValueError, match="perceptual"):
        single_step_loss(truth, truth, LossWeights(), lights)
    with pytest.raises(ValueError, match="lights"):
        single_step_loss(truth, truth, all_on)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"pixel": -1.0}, "`pixel` loss weight"),
        ({"render": float("nan")}, "`render` loss weight"),
        ({"num_render_lights": 0}, "num_render_lights"),
        ({"pixel": 0, "normal": 0, "perceptual": 0, "render": 0, "render_perceptual": 0}, "At least one"),
    ],
)
def test_loss_weights_are_checked(kwargs, message):
    with pytest.raises(ValueError, match=message):
        LossWeights(**kwargs)


def test_render_terms_use_the_requested_lights():
    """8 random lights per iteration (paper): one sRGB rendering per image and light, under different lights."""
    truth = _truth(_batch(16, count=2))
    lights = random_loss_lights(8, torch.Generator().manual_seed(3))
    assert lights.num_lights == 8 and len({tuple(v.tolist()) for v in lights.vectors}) == 8
    renders = render_for_loss(truth, lights)
    assert renders.shape == (16, 3, 16, 16) and 0 <= renders.min() and renders.max() <= 1
    assert not torch.allclose(renders[0], renders[1])


def test_zero_terminal_snr_links_the_two_phases():
    """At t = T the schedule has no signal: the noisy latent is pure noise and the velocity target is `-z0`, which is
    what the single-step phase decodes (`z0 = -v`)."""
    scheduler = chord_scheduler()
    clean, noise = torch.randn(2, 4, 8, 8), torch.randn(2, 4, 8, 8)
    t = torch.full((2,), scheduler.config.num_train_timesteps - 1)
    assert torch.allclose(scheduler.add_noise(clean, noise, t), noise, atol=1e-6)
    assert torch.allclose(scheduler.get_velocity(clean, noise, t), -clean, atol=1e-6)
    assert v_prediction_loss(clean, clean + 1.0).item() == pytest.approx(1.0)


# ------------------------------------------------------------------------------------------------------ perceptual


def test_vgg16_layout_is_torchvisions():
    """Convolutions at the indices of torchvision's `features`; the compared ReLUs follow conv1_2 to conv4_3."""
    model = VGG16Features()
    convs = sorted({int(key.split(".")[0]) for key in model.features.state_dict()})
    assert convs == [0, 2, 5, 7, 10, 12, 14, 17, 19, 21]
    assert PERCEPTUAL_LAYERS == (3, 8, 15, 22)
    outputs = model(torch.rand(1, 3, 32, 32))
    assert [tuple(o.shape[1:]) for o in outputs] == [(64, 32, 32), (128, 16, 16), (256, 8, 8), (512, 4, 4)]
    assert not any(parameter.requires_grad for parameter in model.parameters())


@pytest.mark.parametrize("prefix", ["", "model."])
def test_perceptual_loss_with_weights_from_safetensors(tmp_path, prefix):
    """Random VGG-16 weights saved to safetensors load by name (any prefix, classifier ignored); the loss is 0 for
    equal images, positive otherwise, 1-channel maps work, and only the prediction gets gradients."""
    path = tmp_path / "vgg16.safetensors"
    expected = _random_vgg_file(path, prefix)
    features = load_vgg16_features(path)
    for key, value in features.features.state_dict().items():
        assert torch.equal(value, expected[key])
    loss = PerceptualLoss(features)
    image = torch.rand(2, 3, 32, 32)
    assert loss(image, image).item() == 0.0
    prediction = (image + 0.1 * torch.randn_like(image)).clamp(0, 1).requires_grad_(True)
    value = loss(prediction, image)
    value.backward()
    assert value.item() > 0 and prediction.grad.abs().sum() > 0
    assert loss(torch.rand(2, 1, 32, 32), torch.rand(2, 1, 32, 32)).item() > 0


def test_vgg16_weights_are_read_from_safetensors_only(tmp_path):
    pickle_like = tmp_path / "vgg16.pth"
    pickle_like.write_bytes(b"\x80\x02}q\x00.")  # a pickle's opening bytes: refused, never unpickled
    with pytest.raises(PerceptualWeightsUnavailable, match="only safetensors"):
        load_vgg16_features(pickle_like)
    partial = tmp_path / "partial.safetensors"
    save_file({"features.0.weight": torch.zeros(64, 3, 3, 3)}, str(partial))
    with pytest.raises(PerceptualWeightsUnavailable, match="not a VGG-16 state dict"):
        load_vgg16_features(partial)
    with pytest.raises(PerceptualWeightsUnavailable, match="does not exist"):
        load_vgg16_features(tmp_path / "missing.safetensors")


def test_missing_vgg16_weights_say_how_to_proceed(no_vgg16):
    with pytest.raises(PerceptualWeightsUnavailable) as info:
        load_vgg16_features()
    message = str(info.value)
    assert "HF_HUB_OFFLINE" in message and "timm/vgg16.tv_in1k" in message
    assert "--perceptual_weight 0 --render_perceptual_weight 0" in message and VGG16_WEIGHTS_ENV in message


def test_training_stops_without_vgg16_unless_perceptual_terms_are_off(no_vgg16, tmp_path, capsys):
    """With a perceptual term on and no weights, the run says so and stops (exit 3) before training anything."""
    options = ["--model_config", "tiny", "--resolution", str(SIZE), "--max_train_steps", "1"]
    code = cli_main(["train", *options, "--output_dir", str(tmp_path / "run"), "--render_perceptual_weight", "0"])
    assert code == 3
    error = capsys.readouterr().err
    assert "VGG-16" in error and "--perceptual_weight 0" in error
    assert not (tmp_path / "run" / "metrics.jsonl").exists()  # nothing was trained or validated


# -------------------------------------------------------------------------------------------------- initialisation


def _tiny_stock_unet(seed: int = 0):
    from diffusers import UNet2DConditionModel

    torch.manual_seed(seed)
    return UNet2DConditionModel.from_config(TINY_MODEL_CONFIG["unet"]).eval()


def test_lego_parts_start_as_copies_of_the_stable_diffusion_blocks():
    """With every input given the same latent, each target computes exactly the stock UNet (eq. 2's mean of equal
    input convolutions is the stock `conv_in`; the target blocks are copies)."""
    stock = _tiny_stock_unet()
    lego = lego_unet_from_stable_diffusion(stock).eval()
    latent = torch.randn(1, 4, 8, 8, generator=torch.Generator().manual_seed(1))
    context = torch.randn(1, 77, 32, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        expected = stock(latent, 999, encoder_hidden_states=context).sample
        for target in TARGETS:
            got = lego(target, dict.fromkeys(INPUT_KINDS, latent), 999, encoder_hidden_states=context).sample
            assert (got - expected).abs().max() < 1e-5, target
    with torch.no_grad():
        stock.conv_in.weight.add_(1.0)  # copies, not shared tensors
    assert not torch.equal(lego.conv_ins["render"].weight, stock.conv_in.weight)


def test_stable_diffusion_folder_initialisation(tmp_path):
    """A Stable Diffusion folder (diffusers layout) gives the LEGO UNet, the VAE, Chord's schedule, and the three
    prompt embeddings from its text encoder and tokenizer."""
    from diffusers import AutoencoderKL

    from chord_pipeline.models.configs import TARGET_PROMPTS
    from chord_pipeline.models.tiny_models import tiny_sdxl

    folder = tmp_path / "sd-tiny"
    _tiny_stock_unet().save_pretrained(folder / "unet")
    AutoencoderKL.from_config(TINY_MODEL_CONFIG["vae"]).save_pretrained(folder / "vae")
    # The library's tiny CLIP pair: a text encoder as wide as the tiny UNet's context (32), and its tokenizer.
    components = tiny_sdxl()
    tokenizer, text_encoder = components.tokenizer, components.text_encoder
    tokenizer.save_pretrained(folder / "tokenizer")
    text_encoder.save_pretrained(folder / "text_encoder")

    unet, vae, scheduler = load_stable_diffusion_components(folder)
    assert scheduler.config.prediction_type == "v_prediction" and scheduler.config.rescale_betas_zero_snr
    assert isinstance(vae, AutoencoderKL)
    stock = _tiny_stock_unet()  # what was saved
    for target in TARGETS:
        assert torch.equal(
            unet.first_down_blocks[target].resnets[0].conv1.weight, stock.down_blocks[0].resnets[0].conv1.weight
        )
        assert torch.equal(unet.conv_outs[target].weight, stock.conv_out.weight)
    for target, prompt in TARGET_PROMPTS.items():
        ids = tokenizer(prompt, padding="max_length", max_length=77, truncation=True, return_tensors="pt").input_ids
        with torch.no_grad():
            expected = text_encoder(ids).last_hidden_state[0]
        assert torch.allclose(unet.prompt_embedding(target)[0], expected, atol=1e-6), target
    assert not torch.allclose(unet.prompt_embedding("basecolor"), unet.prompt_embedding("normal"))


def test_model_config_is_checked(tmp_path):
    assert read_model_config("tiny") == TINY_MODEL_CONFIG and read_model_config("tiny") is not TINY_MODEL_CONFIG
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"unet": {}}))
    with pytest.raises(ValueError, match="`unet` and a `vae`"):
        read_model_config(bad)
    with pytest.raises(ValueError, match="model_config"):
        read_model_config(tmp_path / "missing.json")


# ----------------------------------------------------------------------------------------------------------- chain


def test_training_chain_is_the_inference_chain(tiny):
    """The single-step phase runs exactly `ChordPipeline.run_chain`: same basecolor, irradiance, light, normal,
    grid search and roughness/metalness, bit for bit."""
    image = _batch(count=2)["image"]
    model = SingleStepChain(tiny.unet, tiny.vae, tiny.scheduler).eval()
    with torch.no_grad():
        expected = tiny.run_chain(image)
        got = model(image)
    assert set(got) == set(expected)
    for name in expected:
        assert torch.equal(got[name], expected[name]), name
    maps = chain_maps(got)
    assert torch.equal(maps["roughness"], got["rou_met"][:, :1]) and torch.equal(
        maps["metalness"], got["rou_met"][:, 1:2]
    )
    assert torch.allclose(maps["normal"].mul(2).sub(1).norm(dim=1), torch.ones(2, SIZE, SIZE), atol=1e-5)


@pytest.mark.parametrize("chain_gradients", [False, True])
def test_gradients_reach_earlier_steps_only_with_chain_gradients(tiny, chain_gradients):
    """A loss on the normal step trains its own blocks; the basecolor step's blocks get a gradient only through the
    encoded approximate irradiance (`chain_gradients`). The `noise` input never does in this phase, nor the VAE."""
    model = SingleStepChain(tiny.unet, tiny.vae, tiny.scheduler, chain_gradients=chain_gradients).train()
    tiny.unet.zero_grad(set_to_none=True)
    out = model(_batch(count=1)["image"])
    out["normal"].mean().backward()

    def grad_norm(module):
        return sum(p.grad.abs().sum().item() for p in module.parameters() if p.grad is not None)

    assert grad_norm(tiny.unet.last_up_blocks["normal"]) > 0
    assert grad_norm(tiny.unet.conv_ins["noise"]) == 0 and grad_norm(tiny.unet.conv_outs["rou_met"]) == 0
    assert (grad_norm(tiny.unet.conv_outs["basecolor"]) > 0) == chain_gradients
    assert all(p.grad is None for p in tiny.vae.parameters())
    tiny.unet.zero_grad(set_to_none=True)


def test_gradient_checkpointing_gives_the_same_gradients():
    """`--gradient_checkpointing` reaches the blocks of the LEGO UNet's own forward and the VAE decoder."""
    batch = _batch(count=1)
    grads = []
    for checkpointing in (False, True):
        unet, vae, scheduler = random_components("tiny", seed=0)
        ChordPipeline(unet=unet, vae=vae, scheduler=scheduler)  # the padding training uses
        if checkpointing:
            unet.enable_gradient_checkpointing()
            vae.enable_gradient_checkpointing()
            assert unet.first_down_blocks["basecolor"].gradient_checkpointing
        model = SingleStepChain(unet, vae, scheduler).train()
        loss, _ = single_step_loss(
            chain_maps(model(batch["image"])), _truth(batch), LossWeights(perceptual=0, render=0, render_perceptual=0)
        )
        loss.backward()
        grads.append(torch.cat([p.grad.flatten() for p in unet.parameters() if p.grad is not None]))
    assert grads[0].shape == grads[1].shape
    assert torch.allclose(grads[0], grads[1], atol=1e-5, rtol=1e-4)


def test_pretraining_predicts_the_velocity_of_each_chain_step(tiny):
    """Paper eq. 2 with the noisy target: one v-prediction per target, the `noise` input averaged with the step's
    conditions, the target the true velocity of its latent."""
    batch = _batch(count=2)
    model = DiffusionPretraining(tiny.unet, tiny.vae, tiny.scheduler)
    truth = _truth(batch)
    noise = {target: torch.randn(2, 4, 16, 16, generator=torch.Generator().manual_seed(0)) for target in TARGETS}
    last = torch.full((2,), 999)
    with torch.no_grad():
        outputs = model(batch["image"], truth, noise, dict.fromkeys(TARGETS, last))
        targets = target_images(truth)
        for target in TARGETS:
            predicted, velocity = outputs[target]
            clean = model.vae.encode(targets[target] * 2 - 1).latent_dist.mean * model.vae.config.scaling_factor
            assert torch.allclose(velocity, -clean, atol=1e-5), target  # t = T: v = -z0
            assert predicted.shape == velocity.shape
        before = outputs["normal"][0].clone()
        tiny.unet.conv_ins["noise"].weight.add_(0.5)
        after = model(batch["image"], truth, noise, dict.fromkeys(TARGETS, last))["normal"][0]
        tiny.unet.conv_ins["noise"].weight.sub_(0.5)
    assert not torch.allclose(before, after)


# ---------------------------------------------------------------------------------------------------------- script


def test_parse_args_names_the_bad_argument(tmp_path, capsys):
    with pytest.raises(SystemExit):
        parse_args(["--output_dir", str(tmp_path)])
    assert "exactly one of `--pretrained_model_name_or_path`" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse_args(["--model_config", "tiny", "--chord_checkpoint", str(tmp_path)])
    assert "--chord_checkpoint" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse_args(["--model_config", "tiny", "--train_data", str(tmp_path / "nowhere")])
    assert "`--train_data`" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse_args(["--model_config", "tiny", "--pixel_weight", "-1"])
    assert "`pixel` loss weight" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse_args(["--model_config", "tiny", "--report_to", "comet"])
    assert "`--report_to`" in capsys.readouterr().err


def test_checkpoint_pruning_keeps_the_newest(tmp_path):
    for step in (5, 100, 20):
        (tmp_path / f"checkpoint-{step}").mkdir()
    (tmp_path / "checkpoint-final").mkdir()  # not a numbered checkpoint: left alone
    assert [path.name for path in checkpoint_folders(tmp_path)] == ["checkpoint-5", "checkpoint-20", "checkpoint-100"]
    removed = prune_checkpoints(tmp_path, limit=2)
    assert [path.name for path in removed] == ["checkpoint-5", "checkpoint-20"]
    assert sorted(path.name for path in tmp_path.iterdir()) == ["checkpoint-100", "checkpoint-final"]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """The CPU smoke run (`smoke_args`)."""
    return main(parse_args(smoke_args(tmp_path_factory.mktemp("smoke") / "run")))


@pytest.mark.slow  # a training run (the smoke run: 100 steps)
def test_smoke_training_lowers_the_loss_and_raises_held_out_psnr(smoke_run):
    losses = [loss for _, loss in smoke_run.losses]
    assert len(losses) == SMOKE_STEPS and smoke_run.global_step == SMOKE_STEPS
    # Per-step losses vary with the batch's materials: compare the first 20 steps with the last 50.
    first, last = sum(losses[:20]) / 20, sum(losses[-50:]) / 50
    (start_step, start), (end_step, end) = smoke_run.validation[0], smoke_run.validation[-1]
    assert last < 0.9 * first
    assert (start_step, end_step) == (0, SMOKE_STEPS)
    assert end["val/mean_psnr"] > start["val/mean_psnr"] + 2.0
    assert end["val/normal/angular_error"] < start["val/normal/angular_error"]


@pytest.mark.slow  # a training run (the smoke run)
def test_smoke_run_outputs(smoke_run):
    """Checkpoints pruned to the limit; the final folder and the checkpoint load into ChordPipeline with the trained
    weights; the phase's unused `noise` input stayed as initialised; metrics.jsonl holds every step."""
    output_dir = Path(smoke_run.output_dir)
    assert [path.name for path in checkpoint_folders(output_dir)] == [f"checkpoint-{SMOKE_STEPS}"]
    trained = _state(smoke_run.unet)
    for folder in (output_dir, output_dir / f"checkpoint-{SMOKE_STEPS}"):
        loaded = ChordPipeline.from_pretrained(str(folder))
        assert loaded.config.padding == "seamless"
        for key, value in loaded.unet.state_dict().items():
            assert torch.equal(value, trained[key]), (folder, key)
    initial, _, _ = random_components("tiny", seed=0)
    initial_state = initial.state_dict()
    noise_keys = [key for key in trained if key.startswith("conv_ins.noise.")]
    assert noise_keys and all(torch.equal(trained[key], initial_state[key]) for key in noise_keys)
    assert not torch.equal(trained["conv_outs.normal.weight"], initial_state["conv_outs.normal.weight"])
    records = [json.loads(line) for line in (output_dir / "metrics.jsonl").read_text().splitlines()]
    assert sum("loss" in record for record in records) == SMOKE_STEPS
    assert sum("val/mean_psnr" in record for record in records) == 2


@pytest.mark.slow  # a training run (the smoke run)
def test_fine_tuning_starts_from_a_chord_checkpoint(smoke_run, tmp_path):
    """`--chord_checkpoint` takes a checkpoint-N folder: one step from there moves away from exactly those weights.
    The perceptual terms run with a VGG-16 from a local safetensors file."""
    vgg = tmp_path / "vgg16.safetensors"
    _random_vgg_file(vgg)
    checkpoint = Path(smoke_run.output_dir) / f"checkpoint-{SMOKE_STEPS}"
    args = [
        "--chord_checkpoint",
        str(checkpoint),
        "--resolution",
        str(SIZE),
        "--validation_resolution",
        str(SIZE),
        "--lr_warmup_steps",
        "0",
        "--vgg16_weights",
        str(vgg),
        "--max_train_steps",
        "1",
        "--train_batch_size",
        "1",
        "--skip_initial_validation",
        "--num_validation_materials",
        "1",
        "--output_dir",
        str(tmp_path / "fine-tuned"),
    ]
    result = main(parse_args(args))
    start = _state(smoke_run.unet)
    changed = [key for key, value in result.unet.state_dict().items() if not torch.equal(value, start[key])]
    assert changed and len(changed) < len(start)  # moved, from the checkpoint (the noise input is untouched)
    record = json.loads((tmp_path / "fine-tuned" / "metrics.jsonl").read_text().splitlines()[0])
    assert record["loss/perceptual"] > 0 and record["loss/render_perceptual"] > 0


def test_resume_from_latest_checkpoint_is_exact(tmp_path):
    """Stopping at a checkpoint and resuming with `--resume_from_checkpoint latest` ends with the same weights as
    an uninterrupted run, bit for bit (optimizer, schedule, data order, crops, lights restored); it spans two
    epochs, resuming mid-epoch."""
    common = [
        *TINY_ARGS,
        "--num_procedural_materials",
        "8",
        "--train_batch_size",
        "2",
        "--max_train_steps",
        "6",
        "--lr_scheduler",
        "linear",
        "--lr_warmup_steps",
        "2",
        "--checkpointing_steps",
        "3",
        "--skip_initial_validation",
        "--num_validation_materials",
        "1",
    ]
    straight, resumed = straight_and_resumed(main, parse_args, common, tmp_path, "checkpoint-3")
    assert resumed.losses == straight.losses[3:]
    expected = straight.unet.state_dict()
    for key, value in resumed.unet.state_dict().items():
        assert torch.equal(value, expected[key]), key
    loaded = ChordPipeline.from_pretrained(str(tmp_path / "straight" / "checkpoint-3"))
    assert not torch.equal(loaded.unet.conv_outs["basecolor"].weight, expected["conv_outs.basecolor.weight"])


def test_pretraining_phase_trains_the_noise_input(tmp_path):
    result = main(
        parse_args(
            [
                *TINY_ARGS,
                "--phase",
                "pretrain",
                "--max_train_steps",
                "3",
                "--train_batch_size",
                "2",
                "--skip_initial_validation",
                "--num_validation_materials",
                "1",
                "--output_dir",
                str(tmp_path / "pretrain"),
            ]
        )
    )
    initial, _, _ = random_components("tiny", seed=0)
    assert not torch.equal(result.unet.conv_ins["noise"].weight, initial.conv_ins["noise"].weight)
    record = json.loads((tmp_path / "pretrain" / "metrics.jsonl").read_text().splitlines()[0])
    assert set(record) >= {"loss/v_basecolor", "loss/v_normal", "loss/v_rou_met"}


@pytest.mark.slow  # an `accelerate launch` of two processes
def test_two_accelerate_processes_end_with_identical_weights(tmp_path):
    """`accelerate launch` with 2 CPU processes: each trains on its own batches (different losses) and the
    gradients are synchronised (identical weights, changed from the initialisation)."""
    script = tmp_path / "launch.py"
    script.write_text(
        textwrap.dedent(
            """
            import json, sys
            from safetensors.torch import save_file
            from chord_pipeline.training.train_chord import main, parse_args
            result = main(parse_args(sys.argv[1:]))
            rank, out = result.process_index, result.output_dir
            state = {k: v.contiguous() for k, v in result.unet.state_dict().items()}
            save_file(state, f"{out}/rank{rank}.safetensors")
            json.dump(result.local_losses, open(f"{out}/rank{rank}.json", "w"))
            """
        )
    )
    output_dir = tmp_path / "run"
    command = [
        sys.executable,
        "-m",
        "accelerate.commands.launch",
        "--multi_gpu",
        "--num_processes",
        "2",
        "--num_machines",
        "1",
        "--main_process_port",
        str(free_port()),
        "--mixed_precision",
        "no",
        "--dynamo_backend",
        "no",
        str(script),
        *TINY_ARGS,
        "--num_procedural_materials",
        "16",
        "--train_batch_size",
        "1",
        "--max_train_steps",
        "4",
        "--skip_initial_validation",
        "--num_validation_materials",
        "1",
        "--output_dir",
        str(output_dir),
    ]
    env = dict(os.environ, ACCELERATE_USE_CPU="1", OMP_NUM_THREADS="1")
    completed = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert completed.returncode == 0, completed.stderr[-3000:]
    weights = [load_file(str(output_dir / f"rank{rank}.safetensors")) for rank in (0, 1)]
    losses = [json.loads((output_dir / f"rank{rank}.json").read_text()) for rank in (0, 1)]
    assert len(losses[0]) == len(losses[1]) == 4
    assert losses[0] != losses[1]  # different batches per process
    assert weights[0].keys() == weights[1].keys()
    assert all(torch.equal(weights[0][key], weights[1][key]) for key in weights[0])
    initial, _, _ = random_components("tiny", seed=0)
    assert not torch.equal(weights[0]["conv_outs.basecolor.weight"], initial.conv_outs["basecolor"].weight)


def test_chord_train_cli(no_vgg16, tmp_path, capsys):
    """`chord train` forwards every option to the script: --help (0), bad options (2), a missing model (3)."""
    assert cli_main(["train", "--help"]) == 0
    assert "--pretrained_model_name_or_path" in capsys.readouterr().out
    assert cli_main(["train", "--output_dir", str(tmp_path)]) == 2
    assert "exactly one of" in capsys.readouterr().err
    missing = str(tmp_path / "no-such.safetensors")
    options = ["--chord_checkpoint", missing, "--perceptual_weight", "0", "--render_perceptual_weight", "0"]
    assert cli_main(["train", *options, "--output_dir", str(tmp_path / "run")]) == 3
    assert "no-such.safetensors" in capsys.readouterr().err


@pytest.fixture
def fresh_accelerator_state():
    """accelerate keeps one process-wide state, fixed by the first `Accelerator`: a run with another mixed precision
    needs it cleared (as accelerate's own tests do), and cleared again after for the runs that follow."""
    from accelerate.state import AcceleratorState

    AcceleratorState._reset_state(reset_partial_state=True)
    yield
    AcceleratorState._reset_state(reset_partial_state=True)


def test_bf16_autocast_run_keeps_the_vae_as_loaded(tmp_path, monkeypatch, fresh_accelerator_state):
    """`--mixed_precision bf16` (accelerate's autocast, here on the CPU) trains; the frozen VAE is saved exactly as
    it was loaded. Requested trackers that are not installed degrade to metrics.jsonl with a warning."""
    from chord_pipeline.training import train_chord

    monkeypatch.setitem(train_chord.TRACKERS, "tensorboard", "a_tracker_module_that_is_not_installed")
    assert train_chord.available_trackers("tensorboard") == ([], ["tensorboard"])
    options = [*TINY_ARGS, "--max_train_steps", "2", "--train_batch_size", "2", "--mixed_precision", "bf16"]
    options += ["--skip_initial_validation", "--num_validation_materials", "1", "--report_to", "tensorboard"]
    result = main(parse_args([*options, "--output_dir", str(tmp_path / "bf16")]))
    assert len(result.losses) == 2 and all(loss == loss for _, loss in result.losses)  # finite, not NaN
    _, initial_vae, _ = random_components("tiny", seed=0)
    saved = ChordPipeline.from_pretrained(str(tmp_path / "bf16")).vae.state_dict()
    assert all(torch.equal(value, saved[key]) for key, value in initial_vae.state_dict().items())
    assert (tmp_path / "bf16" / "metrics.jsonl").read_text().count("\n") == 3  # 2 steps + the final validation


def test_training_and_validation_on_a_folder_of_materials(tmp_path):
    """`--train_data` and `--validation_data` take MatSynth-style folders (`<category>/<material>/` maps): crops at
    the training resolution, validation on the folder's materials resized and centre-cropped."""
    from chord_pipeline.materials import Material

    generator = torch.Generator().manual_seed(0)
    for category, name in (("wood", "oak"), ("stone", "slate"), ("stone", "granite")):
        maps = {
            key: torch.rand(3 if key in ("basecolor", "normal") else 1, 48, 40, generator=generator)
            for key in ("basecolor", "normal", "height", "roughness", "metalness")
        }
        Material(**maps, tileable=True).save(tmp_path / "library" / category / name)
    options = [*TINY_ARGS, "--train_data", str(tmp_path / "library"), "--validation_data", str(tmp_path / "library")]
    options += ["--max_train_steps", "2", "--train_batch_size", "1", "--skip_initial_validation"]
    args = parse_args([*options, "--wrap_crops", "--output_dir", str(tmp_path / "run")])
    materials = build_validation_materials(args)
    assert [name for name, _ in materials] == ["granite", "slate", "oak"]
    assert all(material.size == (SIZE, SIZE) for _, material in materials)
    result = main(args)
    assert len(result.losses) == 2
    ((step, metrics),) = result.validation
    assert step == 2 and metrics["val/mean_psnr"] > 0
