"""Choosing the device and dtype to run on: `choose_device("auto")`, `choose_dtype(device)`.

`choose_device` picks CUDA, then Apple MPS, then the CPU, and checks that a device asked for by name is there.
`choose_dtype` picks the fastest dtype that is safe for the Chord networks on that device: bfloat16 on CUDA;
bfloat16 on a CPU with native bfloat16 instructions (AVX512-BF16 or AMX-BF16, read from `/proc/cpuinfo` on Linux)
and oneDNN; float32 everywhere else (a CPU without them would emulate bfloat16 slowly, and MPS is kept in float32
because the VAE's float16 activations can overflow).
"""

from __future__ import annotations

from pathlib import Path

import torch

__all__ = [
    "BF16_CPU_FLAGS",
    "DTYPES",
    "choose_device",
    "choose_dtype",
    "cpu_flags",
    "cpu_supports_bf16",
    "resolve_dtype",
]

# Where Linux lists the CPU's feature flags; other systems have no such file (and get float32 on the CPU).
CPUINFO_PATH = Path("/proc/cpuinfo")
# CPU flags that mean native bfloat16 arithmetic (oneDNN uses them for bfloat16 convolutions and matmuls).
BF16_CPU_FLAGS: frozenset[str] = frozenset({"avx512_bf16", "amx_bf16"})
DTYPES: dict[str, torch.dtype] = {
    "float32": torch.float32,
    "bfloat16": torch.bfloat16,
    "float16": torch.float16,
}


def _mps_available() -> bool:
    backend = getattr(torch.backends, "mps", None)
    return bool(backend is not None and backend.is_available())


def choose_device(name: str = "auto") -> torch.device:
    """The device to run on.

    Args:
        name: `"auto"` (CUDA if available, else MPS if available, else the CPU) or a torch device name (`"cpu"`,
            `"cuda"`, `"cuda:1"`, `"mps"`, ...), which is checked to exist.

    Raises:
        ValueError: If `name` is not a device name, or names a device that is not available.
    """
    if not isinstance(name, str):
        raise ValueError(f"`name` must be a device name string, got {type(name).__name__}.")
    if name == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        if _mps_available():
            return torch.device("mps")
        return torch.device("cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, ValueError) as err:
        raise ValueError(f"{name!r} is not a device name (e.g. 'auto', 'cpu', 'cuda', 'cuda:1', 'mps').") from err
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"Device {name!r} was asked for, but CUDA is not available (torch {torch.__version__}).")
        count = torch.cuda.device_count()
        if device.index is not None and device.index >= count:
            raise ValueError(f"Device {name!r} was asked for, but only {count} CUDA device(s) are visible.")
    elif device.type == "mps":
        if not _mps_available():
            raise ValueError(f"Device {name!r} was asked for, but Apple MPS is not available.")
    elif device.type != "cpu":
        backend = getattr(torch, device.type, None)
        is_available = getattr(backend, "is_available", None)
        if callable(is_available) and not is_available():
            raise ValueError(f"Device {name!r} was asked for, but it is not available.")
    return device


def cpu_flags(path: str | Path | None = None) -> frozenset[str]:
    """The CPU's feature flags from `/proc/cpuinfo` (the first `flags` line); empty where there is no such file."""
    path = Path(path) if path is not None else CPUINFO_PATH
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return frozenset()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip().lower() == "flags":
            return frozenset(value.split())
    return frozenset()


def cpu_supports_bf16() -> bool:
    """Whether bfloat16 runs natively on this CPU: oneDNN (mkldnn) is available and the CPU has BF16 instructions."""
    return bool(torch.backends.mkldnn.is_available()) and bool(cpu_flags() & BF16_CPU_FLAGS)


def choose_dtype(device: str | torch.device) -> torch.dtype:
    """The dtype to run the Chord networks in on `device` (see the module docstring)."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.bfloat16
    if device.type == "cpu":
        return torch.bfloat16 if cpu_supports_bf16() else torch.float32
    return torch.float32


def resolve_dtype(name: str, device: str | torch.device) -> torch.dtype:
    """`"auto"` -> `choose_dtype(device)`; `"float32"`, `"bfloat16"`, `"float16"` -> that dtype."""
    if name == "auto":
        return choose_dtype(device)
    if name not in DTYPES:
        raise ValueError(f"`dtype` must be 'auto' or one of {tuple(DTYPES)}, got {name!r}.")
    return DTYPES[name]
