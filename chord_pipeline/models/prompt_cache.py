"""A cache of the prompt embeddings an official checkpoint's text encoder gives.

Loading an official-layout checkpoint runs its CLIP text encoder once, in float32 as the reference does, on the three
target prompts: converting its 340 M weights and the forward pass are about half of `from_official_checkpoint` on a
CPU (README, Performance). What comes out depends only on the text encoder's weights, the tokenisation and the
architecture, so it is kept in a small safetensors file (three `[77, 1024]` float32 tensors, under 1 MB) whose name
is a hash of them:

- the checkpoint's content: the SHA-256 of its hub blob when it comes from the Hugging Face cache (the blob's file
  name is that hash), else its resolved path, size and modification time;
- the tokeniser (the built-in SD 2 token ids, or the tokenizer folder's files with their sizes and times) and the
  text encoder's config.

The folder is `$CHORD_CACHE_DIR`, else `$XDG_CACHE_HOME/chord_pipeline`, else `~/.cache/chord_pipeline`;
`CHORD_CACHE_DIR=""` turns the cache off. A cache file that cannot be read, is not what it should be, or cannot be
written is passed over with a warning: the embeddings are then computed, never wrong and never an error.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Mapping
from pathlib import Path

import torch
from diffusers.utils import logging
from safetensors.torch import load_file, save

from ..utils.files import atomic_write_bytes

logger = logging.get_logger(__name__)

CACHE_ENV = "CHORD_CACHE_DIR"
# Bump when what is cached, or how it is computed, changes.
FORMAT_VERSION = 1
_BLOB_NAME = re.compile(r"[0-9a-f]{64}")


def cache_dir() -> Path | None:
    """The cache folder (see the module docstring), or None when `CHORD_CACHE_DIR` is set empty."""
    configured = os.environ.get(CACHE_ENV)
    if configured is not None:
        return Path(configured).expanduser() if configured.strip() else None
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "chord_pipeline"


def _file_identity(path: Path) -> list:
    """What identifies a file's content: its hub blob's SHA-256, or its resolved path, size and mtime."""
    resolved = path.resolve()
    if resolved.parent.name == "blobs" and _BLOB_NAME.fullmatch(resolved.name):
        return ["sha256", resolved.name]
    stat = resolved.stat()
    return ["file", str(resolved), stat.st_size, stat.st_mtime_ns]


def embeddings_key(
    checkpoint: str | os.PathLike, tokenizer_dir: str | os.PathLike | None, text_config: Mapping
) -> str:
    """The cache key of the prompt embeddings of `checkpoint`'s text encoder (hex SHA-256)."""
    if tokenizer_dir is None:
        tokenizer = ["sd2-token-ids"]
    else:
        folder = Path(tokenizer_dir)
        tokenizer = [_file_identity(file) for file in sorted(folder.iterdir()) if file.is_file()]
    parts = {
        "version": FORMAT_VERSION,
        "checkpoint": _file_identity(Path(checkpoint)),
        "tokenizer": tokenizer,
        "text_config": dict(text_config),
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


def _cache_file(key: str) -> Path | None:
    folder = cache_dir()
    return None if folder is None else folder / f"prompt_embeddings-{key}.safetensors"


def load_embeddings(key: str, names: tuple[str, ...], length: int) -> dict[str, torch.Tensor] | None:
    """The cached embeddings of `key`, or None when there are none, or when the file does not hold exactly `names`,
    each a float32 `[length, dim]` tensor of one `dim` (a warning then says so)."""
    path = _cache_file(key)
    if path is None or not path.is_file():
        return None
    try:
        embeddings = load_file(path)
    except Exception as error:  # a truncated or foreign file: computed again, and rewritten
        logger.warning(f"Ignoring the prompt-embedding cache {path}: {error}")
        return None
    shapes = {tuple(tensor.shape) for tensor in embeddings.values()}
    expected = (
        set(embeddings) == set(names)
        and all(tensor.dtype == torch.float32 for tensor in embeddings.values())
        and len(shapes) == 1
        and len(next(iter(shapes))) == 2
        and next(iter(shapes))[0] == length
    )
    if not expected:
        logger.warning(f"Ignoring the prompt-embedding cache {path}: not the expected tensors")
        return None
    return embeddings


def store_embeddings(key: str, embeddings: Mapping[str, torch.Tensor]) -> Path | None:
    """Writes `embeddings` (float32) under `key`, atomically; returns the file, or None when the cache is off or
    the folder cannot be written (a warning then says so)."""
    path = _cache_file(key)
    if path is None:
        return None
    data = save({name: tensor.detach().float().contiguous().cpu() for name, tensor in embeddings.items()})
    try:
        return atomic_write_bytes(path, data)
    except OSError as error:
        logger.warning(f"Could not write the prompt-embedding cache {path}: {error}")
        return None
