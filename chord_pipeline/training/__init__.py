"""Training Chord: the estimator's two phases and the SDXL texture LoRA of the generation stage (paper sections 4-5).

- `train_chord`: the estimator's training script (`parse_args` + `main`, accelerate), also `chord train`.
- `train_text_to_texture_lora_sdxl`: the SDXL texture LoRA script, also `chord train-lora`.
- `common`: what both scripts share (their common options, accelerator set-up, schedule, checkpoints, the loop).
- `chain`: the networks of one training step per phase (`SingleStepChain`, `DiffusionPretraining`).
- `losses`: the objectives (v-prediction loss; paper eq. 9 with every term switchable).
- `perceptual`: VGG-16 features in plain torch, weights from safetensors.
- `initialization`: Stable Diffusion 2.1, Chord checkpoint or random (tiny) starting points.
- `data`: the captioned texture library of the LoRA (materials rendered under the Chord lighting).

The modules import diffusers; import them directly (`from chord_pipeline.training.losses import ...`).
"""
