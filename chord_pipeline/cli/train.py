"""`chord train` and `chord train-lora`: the training scripts of `chord_pipeline.training` as subcommands.

  chord train [OPTIONS]       the Chord estimator (pre-training or single-step phase); `chord train --help`
  chord train-lora [OPTIONS]  a texture LoRA for SDXL, the generation stage; `chord train-lora --help`

Both run in the current process (one device). For several GPUs or processes, launch the same scripts with
accelerate: `accelerate launch -m chord_pipeline.training.train_chord [OPTIONS]` (or
`...train_text_to_texture_lora_sdxl`), which take exactly the same options.

Exit codes: 0 trained, 2 bad options, 3 a model or the VGG-16 weights of the perceptual terms could not be loaded.
"""

from __future__ import annotations

import argparse

from .common import ExitCode, write_line

_SCRIPTS = {
    "train": ("chord_pipeline.training.train_chord", "train the Chord estimator (single-step or pre-training phase)"),
    "train-lora": (
        "chord_pipeline.training.train_text_to_texture_lora_sdxl",
        "train an SDXL texture LoRA for the generation stage",
    ),
}


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    for command, (module, help_text) in _SCRIPTS.items():
        # The script parses its own options (and --help), so they are documented once, in the script: this parser
        # takes every argument as a plain string (no option prefix of its own, so `--x` is not read as an option).
        parser = subparsers.add_parser(command, help=help_text, description=__doc__, add_help=False, prefix_chars="+")
        parser.add_argument("script_args", nargs="*")
        parser.set_defaults(run=run, script_module=module, prog_name=f"chord {command}")


def run(args: argparse.Namespace) -> int:
    import importlib

    from ..models.official_checkpoint import ChordWeightsNotFoundError
    from ..training.initialization import ModelLoadError
    from ..training.perceptual import PerceptualWeightsUnavailable

    script = importlib.import_module(args.script_module)
    try:
        options = script.parse_args(args.script_args)
    except SystemExit as exit_:  # argparse: --help (0) or bad options (2)
        return ExitCode.OK if exit_.code in (0, None) else ExitCode.USAGE
    try:
        script.main(options)
    except (PerceptualWeightsUnavailable, ChordWeightsNotFoundError, ModelLoadError) as error:
        write_line(f"{args.prog_name}: {error}")
        return ExitCode.NO_MODEL
    except ValueError as error:
        write_line(f"{args.prog_name}: {error}")
        return ExitCode.USAGE
    return ExitCode.OK
