"""Time and peak memory of `ChordPipeline.from_official_checkpoint` on a real-size checkpoint.

The published `chord_v1.safetensors` is gated, so the benchmark writes a file of the same size and layout (the
1,882 tensors, 1.38 B parameters of `official_layout` for the built-in SD 2.1-base configs, bfloat16, prior light
float32; about 2.8 GB) with random values, once: it is kept in `--workdir` (the system temp dir by default) and
reused by later runs. Each measurement runs in a fresh subprocess, so its peak resident memory (which counts the
touched pages of the memory-mapped file) and its caches are its own:

- `cold`: the file's pages are dropped from the page cache first (`posix_fadvise(DONTNEED)`, which needs no root
  and touches no other file), so reading it hits the disk;
- `warm`: the file is in the page cache (the resident share is printed, read with `fincore` where installed).

The three prompt embeddings are computed by the text encoder on a first load and kept in a small cache file
(`chord_pipeline.models.prompt_cache`, here in `--workdir`), which later loads of the same file read instead: the
`prompts` column says which the run did (the cache is emptied before each `computed` run).

Each run reports the whole `from_official_checkpoint` call, then `page-in`, the time to read one byte of every page
of every weight afterwards (what the mapped weights cost on their first use, on top of the computation), and the
phases of the same loading run step by step (`chord_pipeline.models.loading_official`): `split` read the file's
header and rename its keys, `read` map the tensors, `build` the modules on the meta device, `check` the keys and
shapes against them, `text` the text encoder's float32 weights and the three prompt embeddings, `assign` the UNet's
and VAE's weights (converted to the requested dtype, convolution weights to `channels_last`), `pipeline` the
pipeline's construction.

    python benchmarks/bench_loading.py                        # bfloat16 and float32, 1 cold + 2 warm runs each
    python benchmarks/bench_loading.py --dtypes bfloat16 --repeats 3 --workdir /data/tmp
    python benchmarks/bench_loading.py --delete               # remove the cached file afterwards
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FILE_NAME = "chord_v1_random_layout.safetensors"
POOL_SIZE = (1 << 22) + 7  # random values the file's tensors are cut from (not a power of two: no alignment)
STD = 0.02  # weights ~ N(0, STD); 1-D weights (the norms' scales) ~ 1 + N(0, STD): finite prompt embeddings
PHASES = ("split", "read", "build", "check", "text", "assign", "pipeline")


def write_random_checkpoint(path: Path, seed: int = 0) -> None:
    """Writes a random-valued checkpoint in the official Chord v1 layout (built-in SD 2.1-base configs) to `path`.

    The tensors are streamed to the file in the safetensors format (an 8-byte little-endian header size, a JSON
    header of dtypes, shapes and data offsets padded to 8 bytes, then the data in header order), so at most a pool
    of random values is in memory, never the 2.8 GB. Each tensor is a run of that pool, starting where the last
    one stopped.
    """
    import torch

    from chord_pipeline.models.configs import (
        SD21_BASE_TEXT_ENCODER_CONFIG,
        SD21_BASE_UNET_CONFIG,
        SD21_BASE_VAE_CONFIG,
    )
    from chord_pipeline.models.loading_official import build_official_modules
    from chord_pipeline.models.official_checkpoint import PRIOR_LIGHT_KEYS, official_layout

    unet, vae, text_encoder = build_official_modules(
        SD21_BASE_UNET_CONFIG, SD21_BASE_VAE_CONFIG, SD21_BASE_TEXT_ENCODER_CONFIG
    )
    layout = official_layout(unet, vae, text_encoder)
    generator = torch.Generator().manual_seed(seed)
    noise = torch.randn(POOL_SIZE, generator=generator) * STD
    pools = {
        name: (values.to(torch.bfloat16).view(torch.int16).numpy().tobytes(), 2)
        for name, values in (("weight", noise), ("scale", noise + 1.0))
    }
    light = torch.tensor([-0.57735, -0.57735, 0.57735, 2.347, 2.131, 2.079]).numpy().tobytes()
    header, offset, order = {}, 0, []
    for key, shape in layout.items():
        numel = 1
        for size in shape:
            numel *= size
        if key in PRIOR_LIGHT_KEYS:
            header[key] = {"dtype": "F32", "shape": list(shape), "data_offsets": [offset, offset + 4 * numel]}
            order.append((key, None, 4 * numel))
        else:
            pool = "scale" if len(shape) == 1 and key.endswith(".weight") else "weight"
            header[key] = {"dtype": "BF16", "shape": list(shape), "data_offsets": [offset, offset + 2 * numel]}
            order.append((key, pool, 2 * numel))
        offset = header[key]["data_offsets"][1]
    header["__metadata__"] = {"format": "pt", "note": "random values in the official Chord v1 layout"}
    encoded = json.dumps(header, separators=(",", ":")).encode()
    encoded += b" " * (-(8 + len(encoded)) % 8)
    partial = path.with_suffix(".partial")
    cursor = 0
    with open(partial, "wb") as file:
        file.write(len(encoded).to_bytes(8, "little"))
        file.write(encoded)
        for key, pool, nbytes in order:
            if pool is None:
                file.write(light[:12] if key.endswith("direction") else light[12:])
                continue
            data = pools[pool][0]
            while nbytes:
                run = min(nbytes, len(data) - cursor)
                file.write(memoryview(data)[cursor : cursor + run])
                cursor, nbytes = (cursor + run) % len(data), nbytes - run
        file.flush()
        os.fsync(file.fileno())
    partial.replace(path)


def checkpoint_path(workdir: Path) -> Path:
    """The cached random checkpoint in `workdir`, written first if it is missing or unreadable."""
    from safetensors import safe_open

    path = workdir / FILE_NAME
    if path.is_file():
        try:
            with safe_open(str(path), framework="pt") as file:
                if len(list(file.keys())) == 1882:
                    return path
        except Exception as error:  # a truncated or foreign file: write it again
            print(f"rewriting {path}: {error}")
    workdir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    print(f"writing the random real-size checkpoint {path} (once)...", flush=True)
    write_random_checkpoint(path)
    print(f"  {path.stat().st_size / 1e9:.2f} GB in {time.perf_counter() - start:.1f} s", flush=True)
    return path


def drop_from_page_cache(path: Path) -> None:
    """Asks the kernel to drop `path`'s clean pages from the page cache (no root needed, other files untouched)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)


def resident_share(path: Path) -> str:
    """The share of `path` in the page cache as `fincore` reports it, or "?" without `fincore`."""
    if shutil.which("fincore") is None:
        return "?"
    out = subprocess.run(
        ["fincore", "--bytes", "--noheadings", "--output", "RES", str(path)], capture_output=True, text=True
    )
    try:
        return f"{100 * int(out.stdout.split()[0]) / path.stat().st_size:.0f}%"
    except (IndexError, ValueError):
        return "?"


def rss_mib() -> float:
    """The resident memory now (mapped file pages included)."""
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * resource.getpagesize() / 2**20


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def page_in(modules) -> None:
    """Reads one byte of every 4 KiB page of every weight, so that lazily mapped pages are read in (and little else
    is computed)."""
    import torch

    for module in modules:
        for tensor in (*module.parameters(), *module.buffers()):
            torch.tensor([], dtype=torch.uint8).set_(tensor.untyped_storage())[::4096].sum()


def worker(path: Path, dtype_name: str, mode: str) -> dict:
    """One measurement in this (fresh) process: `total` (the public call) or `phases` (the same steps timed)."""
    start = time.perf_counter()
    import torch

    from chord_pipeline.models import loading_official
    from chord_pipeline.models.loading_official import compute_prompt_embeddings
    from chord_pipeline.pipelines.chord import ChordPipeline

    result = {"import": time.perf_counter() - start, "threads": torch.get_num_threads()}
    dtype = getattr(torch, dtype_name)
    base_rss = peak_rss_mib()
    if mode == "total":
        start = time.perf_counter()
        pipe = ChordPipeline.from_official_checkpoint(path, torch_dtype=dtype)
        result["total"] = time.perf_counter() - start
    else:
        from diffusers import DDIMScheduler

        from chord_pipeline.models.configs import (
            CHORD_SCHEDULER_CONFIG,
            SD21_BASE_TEXT_ENCODER_CONFIG,
            SD21_BASE_UNET_CONFIG,
            SD21_BASE_VAE_CONFIG,
        )

        configs = (SD21_BASE_UNET_CONFIG, SD21_BASE_VAE_CONFIG, SD21_BASE_TEXT_ENCODER_CONFIG)
        timings: dict[str, float] = {}
        unet, vae = loading_official.load_official_checkpoint(
            path,
            *configs,
            torch_dtype=dtype,
            prompt_embeddings=compute_prompt_embeddings,
            memory_format=torch.channels_last,  # as `from_official_checkpoint` asks
            timings=timings,
        )
        result.update(timings)
        start = time.perf_counter()
        scheduler = DDIMScheduler.from_config(CHORD_SCHEDULER_CONFIG)
        pipe = ChordPipeline(unet=unet, vae=vae, scheduler=scheduler, padding="seamless")
        pipe.set_memory_format(torch.channels_last)  # as `from_official_checkpoint` does (nothing left to copy)
        pipe.set_fast_upsampling(True)
        result["pipeline"] = time.perf_counter() - start
        result["total"] = sum(result[phase] for phase in PHASES)
    start = time.perf_counter()
    page_in((pipe.unet, pipe.vae))
    result["page-in"] = time.perf_counter() - start
    result["peak_rss_mib"] = peak_rss_mib()
    result["rss_mib"] = rss_mib()
    result["rss_over_import_mib"] = result["peak_rss_mib"] - base_rss
    assert pipe.unet.dtype == dtype and torch.isfinite(pipe.unet.prompt_embeds).all()
    return result


def run_worker(path: Path, dtype: str, mode: str, threads: int | None, embedding_cache: Path) -> dict:
    env = dict(os.environ, CHORD_CACHE_DIR=str(embedding_cache))
    if threads:
        env["OMP_NUM_THREADS"] = str(threads)
    command = [sys.executable, __file__, "--worker", mode, "--dtypes", dtype, "--checkpoint", str(path)]
    out = subprocess.run(command, capture_output=True, text=True, env=env)
    if out.returncode != 0:
        raise RuntimeError(f"worker failed ({' '.join(command)}):\n{out.stderr[-4000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def load_average() -> str:
    return " ".join(f"{value:.2f}" for value in os.getloadavg())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workdir", type=Path, default=Path(tempfile.gettempdir()) / "chord_bench_loading")
    parser.add_argument("--dtypes", nargs="+", default=["bfloat16", "float32"], choices=["bfloat16", "float32"])
    parser.add_argument("--repeats", type=int, default=2, help="warm runs per dtype, after the cold one")
    parser.add_argument("--threads", type=int, default=None, help="OMP_NUM_THREADS of the runs (torch's default)")
    parser.add_argument("--delete", action="store_true", help="delete the cached checkpoint at the end")
    parser.add_argument("--worker", choices=["total", "phases"], help=argparse.SUPPRESS)
    parser.add_argument("--checkpoint", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.checkpoint, args.dtypes[0], args.worker)))
        return

    path = checkpoint_path(args.workdir)
    size = path.stat().st_size / 1e9
    print(f"checkpoint {path} ({size:.2f} GB), {os.cpu_count()} CPUs, load average {load_average()}")
    columns = ("dtype", "run", "cache", "prompts", "import", "total", "page-in", *PHASES, "peak MiB", "end MiB")
    print(" ".join(f"{name:>8}" for name in columns))
    embedding_cache = args.workdir / "prompt_embeddings"
    for dtype in args.dtypes:
        runs = [
            ("cold", "total", "computed"),
            ("warm", "total", "computed"),
            *[("warm", "total", "cached")] * args.repeats,
            ("warm", "phases", "computed"),
        ]
        for cache, mode, prompts in runs:
            if cache == "cold":
                drop_from_page_cache(path)
            if prompts == "computed":
                shutil.rmtree(embedding_cache, ignore_errors=True)
            share = resident_share(path)
            result = run_worker(path, dtype, mode, args.threads, embedding_cache)
            cells = [dtype[:8], mode, f"{cache} {share}", prompts]
            cells += [f"{result[name]:.2f}" if name in result else "" for name in ("import", "total", "page-in")]
            cells += [f"{result[name]:.2f}" if mode == "phases" else "" for name in PHASES]
            cells += [f"{result['peak_rss_mib']:.0f}", f"{result['rss_mib']:.0f}"]
            print(" ".join(f"{cell:>8}" for cell in cells), flush=True)
    print(f"threads per run: {result['threads']}; load average after: {load_average()}")
    print("times in seconds; peak / end MiB: the worker's resident memory, at its peak and after the run (imports")
    print("and the mapped file's pages that the pipeline holds included); prompts: the three prompt embeddings")
    print("computed by the text encoder, or read from the cache the previous load wrote (models.prompt_cache)")
    if args.delete:
        path.unlink()
        print(f"deleted {path}")


if __name__ == "__main__":
    main()
