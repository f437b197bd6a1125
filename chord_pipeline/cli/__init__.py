"""The `chord` command line: one subcommand per job (`chord --help`)."""

from __future__ import annotations

import argparse
import sys

from . import adjust, demo, estimate, evaluate, generate, train


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="chord",
        description="Chord: PBR materials from texture images (generate, estimate, adjust, export, evaluate).",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (demo, generate, estimate, adjust, evaluate, train):
        module.add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
