"""A reversible switch that makes the convolutions of diffusion models and VAEs pad periodically, so images tile.

A convolutional network whose every padding is circular is equivariant to circular shifts (by multiples of its total
stride): the image it produces wraps around at its borders and tiles without a seam. Two things pad in the UNets and
VAEs of Stable Diffusion / SDXL:

- `torch.nn.Conv2d` itself, which honours its `padding_mode` attribute at run time. `set_conv_padding` switches it
  between `"zeros"` and `"circular"` on every `nn.Conv2d` (subclasses included, e.g. the base layers of LoRA / PEFT
  wrappers and diffusers' `LoRACompatibleConv`).
- diffusers' `Downsample2D` with `use_conv=True` and `padding=0` (the downsamplers of the SD / SDXL VAE encoder),
  which pads its input by hand with zeros by `(0, 1, 0, 1)` before its stride-2 convolution. `padding_mode` never
  reaches that pad, so an encoder with circular convolutions alone still sees a seam. Here a forward pre-hook on the
  inner convolution replaces the zero row and column with the first row and column of the unpadded input, which is
  exactly circular padding by `(0, 1, 0, 1)`. Removing the hook restores the original computation bit for bit.
  diffusers is neither edited nor monkey-patched; if a future diffusers changes how `Downsample2D` pads, the
  shift-equivariance tests of the encoder in `tests/test_seamless.py` fail.

The circular padding itself is `periodic_pad`, not `F.pad(..., mode="circular")`: one allocation in the input's
memory format, the interior copied once and the borders from it. `F.pad`'s circular mode builds its result piece by
piece and always returns a contiguous tensor, so on a `channels_last` network it was about 4x slower than this and
threw the fast layout away before every convolution (the convolution then converted back). A circular convolution's
`_conv_forward` is swapped for one that pads with `periodic_pad`, then convolves without padding, which is what
`nn.Conv2d` itself computes in circular mode; switching back to zeros removes the swap.

Two ways to switch, for two uses:

- In place (`set_conv_padding`, `make_seamless`): the modules themselves change, for every caller, until switched
  back. For a model one owns (a training script, a notebook).
- For one call (`padding_scope`, `seamless_scope`): the modules are left as they are; their convolutions read the
  padding of the scope the current thread (or task) is in from a `contextvars.ContextVar`, so two calls on two
  threads over the same shared networks each get their own padding. The first scope over a convolution gives it a
  forward that consults the scope (and otherwise does exactly what its `padding_mode` says); nothing else changes.
  Pipelines shared by several requests (`ChordPipeline.__call__(padding=...)`, the SDXL generator) use this.

Not covered: `nn.ConvTranspose2d` (torch only supports zero padding there; the SD / SDXL UNets and VAEs do not use
it), 1D / 3D convolutions, other hand-written pads (e.g. the causal pads of video VAEs), and any non-convolutional
position dependence (absolute position embeddings of DiT transformers make them non-equivariant whatever the
padding). The switch changes run-time attributes only: it is not saved by `save_pretrained` or in a state dict.
"""

from __future__ import annotations

import contextlib
import contextvars
import types
from collections.abc import Iterator, Mapping, Sequence
from typing import Any, Literal

import torch
import torch.nn.functional as F
from diffusers.models.downsampling import Downsample2D
from torch import nn

__all__ = [
    "CONV_PADDING_MODES",
    "ConvPaddingMode",
    "effective_padding_mode",
    "get_conv_padding",
    "make_seamless",
    "memory_format_of",
    "padding_scope",
    "periodic_pad",
    "seamless_scope",
    "set_conv_padding",
]

# How one convolution pads: the `padding_mode` values of `torch.nn.Conv2d` this switch sets. (A `ChordPipeline`'s
# `padding` option is another thing: a preset naming which of its networks pad circularly, see
# `chord_pipeline.pipelines.chord.pipeline_chord.PaddingMode`.)
ConvPaddingMode = Literal["zeros", "circular"]
CONV_PADDING_MODES: tuple[str, ...] = ("zeros", "circular")
# The pad `Downsample2D.forward` applies by hand when `use_conv and padding == 0` (left, right, top, bottom).
_HAND_PAD = (0, 1, 0, 1)
# Where the handle of the hand-pad hook lives on its `Downsample2D`.
_HOOK_ATTR = "_chord_seamless_hook"
# Pipeline components left alone unless named explicitly: text encoders have no spatial convolutions, and the CLIP
# vision towers of image encoders and safety checkers only have a patch convolution, which must not wrap around.
_SKIPPED_COMPONENT_PREFIXES: tuple[str, ...] = ("text_encoder", "image_encoder", "safety_checker")


def _expected_reversed_padding(conv: nn.Conv2d) -> list[int]:
    """The `F.pad` argument that `conv.padding` implies (what `_ConvNd.__init__` computes)."""
    if isinstance(conv.padding, str):
        if conv.padding == "valid":
            return [0, 0, 0, 0]
        pads: list[int] = []
        # "same": F.pad lists the last dimension first.
        for dilation, kernel in zip(reversed(conv.dilation), reversed(conv.kernel_size), strict=True):
            total = dilation * (kernel - 1)
            pads += [total // 2, total - total // 2]
        return pads
    return [p for p in reversed(conv.padding) for _ in range(2)]


def _is_padded(conv: nn.Conv2d) -> bool:
    # A convolution without padding computes the same thing in every padding mode; leaving it alone spares the copy
    # that `F.pad` makes in non-zero modes even when the pad is empty (1x1 convolutions are common in UNets).
    return any(p != 0 for p in _expected_reversed_padding(conv))


def _iter_convs(module: nn.Module) -> list[tuple[str, nn.Conv2d]]:
    # `named_modules` visits each module once even when it is registered under two names, as `Downsample2D` does
    # (`conv` and `Conv2d_0`).
    return [(name, m) for name, m in module.named_modules() if isinstance(m, nn.Conv2d) and _is_padded(m)]


def _iter_unpadded_convs(module: nn.Module) -> list[nn.Conv2d]:
    return [m for m in module.modules() if isinstance(m, nn.Conv2d) and not _is_padded(m)]


def _iter_hand_pads(module: nn.Module) -> list[tuple[str, Downsample2D]]:
    # Exactly the condition under which `Downsample2D.forward` pads by hand.
    return [
        (name, m)
        for name, m in module.named_modules()
        if isinstance(m, Downsample2D) and m.use_conv and m.padding == 0
    ]


def memory_format_of(tensor: torch.Tensor) -> torch.memory_format:
    """`torch.channels_last` for a 4-D tensor laid out channels-last (and not also contiguous, as tensors with one
    channel or one pixel are), else `torch.contiguous_format`: the layout a result made from `tensor` should keep."""
    if tensor.dim() == 4 and tensor.is_contiguous(memory_format=torch.channels_last) and not tensor.is_contiguous():
        return torch.channels_last
    return torch.contiguous_format


def periodic_pad(tensor: torch.Tensor, pads: Sequence[int]) -> torch.Tensor:
    """Pads the last two dimensions of `tensor` periodically (wrap-around), as `F.pad(tensor, pads, "circular")`.

    `pads` is `(left, right, top, bottom)`, each at most the size of its dimension. The result keeps the input's
    memory format (`channels_last` stays `channels_last`): one allocation, the interior copied in, the top and bottom
    rows from the input, then the left and right columns (corners included) from the result itself.
    """
    left, right, top, bottom = pads
    height, width = tensor.shape[-2:]
    if not (0 <= top <= height and 0 <= bottom <= height and 0 <= left <= width and 0 <= right <= width):
        raise ValueError(f"`pads` must be non-negative and at most the size they pad {(height, width)}, got {pads}.")
    out = torch.empty(
        (*tensor.shape[:-2], height + top + bottom, width + left + right),
        dtype=tensor.dtype,
        device=tensor.device,
        memory_format=memory_format_of(tensor),
    )
    out[..., top : top + height, left : left + width] = tensor
    if top:
        out[..., :top, left : left + width] = tensor[..., height - top :, :]
    if bottom:
        out[..., top + height :, left : left + width] = tensor[..., :bottom, :]
    if left:
        out[..., :, :left] = out[..., :, width : width + left]
    if right:
        out[..., :, left + width :] = out[..., :, left : left + right]
    return out


def _periodic_conv_forward(
    conv: nn.Conv2d, input: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None
) -> torch.Tensor:
    """`nn.Conv2d._conv_forward` in circular mode, padding with `periodic_pad` (same values, the input's layout)."""
    padded = periodic_pad(input, conv._reversed_padding_repeated_twice)
    return F.conv2d(padded, weight, bias, conv.stride, 0, conv.dilation, conv.groups)


def _circular_hand_pad_hook(conv: nn.Module, args: tuple[Any, ...]) -> tuple[Any, ...]:
    """Forward pre-hook of a hand-padding `Downsample2D`'s `conv`: turns its zero pad into a circular one.

    The input arrives padded with a zero last row and last column. Cropping them and padding the rest circularly by
    `(0, 1, 0, 1)` replaces them by the first row and column (the corner by the first pixel). It is out of place, so
    autograd sees an ordinary indexing and padding of the input.
    """
    hidden_states = args[0]
    unpadded = hidden_states[..., :-1, :-1]
    return (periodic_pad(unpadded, _HAND_PAD), *args[1:])


# --- Padding for one call --------------------------------------------------------------------------------------------

# The padding of the current scope: id(convolution) -> "circular" / "zeros" for padded convolutions, and
# id(hand-padding `Downsample2D`'s inner convolution) -> "circular" / "constant" for its hand pad. Empty: no scope.
_NO_SCOPE: Mapping[int, str] = types.MappingProxyType({})
_SCOPE: contextvars.ContextVar[Mapping[int, str]] = contextvars.ContextVar("chord_padding_scope", default=_NO_SCOPE)
# Set on a convolution whose forward consults the scope.
_SCOPED_ATTR = "_chord_padding_scoped"


def effective_padding_mode(conv: nn.Conv2d) -> str:
    """How `conv` pads now, on this thread: the current scope's mode for it (`padding_scope`), else its own
    `padding_mode`. Code that computes a convolution's forward another way (the sub-pixel upsamplers of
    `chord_pipeline.models.upsampling`) reads this, never `padding_mode` alone."""
    return _SCOPE.get().get(id(conv), conv.padding_mode)


def _scoped_conv_forward(
    conv: nn.Conv2d, input: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None
) -> torch.Tensor:
    """The forward of a padded convolution that follows the current scope, else its own `padding_mode`."""
    mode = effective_padding_mode(conv)
    if mode == "circular":
        return _periodic_conv_forward(conv, input, weight, bias)
    if mode == "zeros":
        return F.conv2d(input, weight, bias, conv.stride, conv.padding, conv.dilation, conv.groups)
    return type(conv)._conv_forward(conv, input, weight, bias)  # "reflect" / "replicate": torch's own


def _scoped_hand_pad_forward(
    conv: nn.Conv2d, input: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None
) -> torch.Tensor:
    """The forward of a hand-padding `Downsample2D`'s inner convolution: in a scope, its input's last row and column
    (the hand pad, whatever hooks made of it) are replaced by the scope's: the first row and column, or zeros."""
    mode = _SCOPE.get().get(id(conv))
    if mode is not None:
        unpadded = input[..., :-1, :-1]
        input = periodic_pad(unpadded, _HAND_PAD) if mode == "circular" else F.pad(unpadded, _HAND_PAD)
    return type(conv)._conv_forward(conv, input, weight, bias)


def _make_scoped(conv: nn.Conv2d, forward: Any) -> None:
    # One attribute assignment, the same for every thread: safe to repeat, and a no-op the second time.
    if not getattr(conv, _SCOPED_ATTR, False):
        conv._conv_forward = types.MethodType(forward, conv)
        setattr(conv, _SCOPED_ATTR, True)


def _scope_modes(module: nn.Module, mode: str, hand_pad: bool) -> dict[int, str]:
    modes: dict[int, str] = {}
    for _, conv in _iter_convs(module):
        _make_scoped(conv, _scoped_conv_forward)
        modes[id(conv)] = mode
    for name, down in _iter_hand_pads(module):
        if not isinstance(down.conv, nn.Conv2d):
            raise ValueError(
                f"`{name}`'s convolution is a {type(down.conv).__name__}, not an nn.Conv2d: its hand pad can only be "
                "switched in place (`set_conv_padding`)."
            )
        _make_scoped(down.conv, _scoped_hand_pad_forward)
        modes[id(down.conv)] = "circular" if hand_pad else "constant"
    return modes


@contextlib.contextmanager
def padding_scope(*settings: tuple[nn.Module, ConvPaddingMode, bool]) -> Iterator[None]:
    """Pads the given modules' convolutions as asked for the calls made inside the block, on this thread only.

    ```py
    >>> with padding_scope((vae, "circular", True), (unet, "zeros", False)):
    ...     latent = vae.encode(image).latent_dist.mean  # circular here; other threads see the VAE unchanged
    ```

    Args:
        settings: `(module, mode, hand_pad)` triples: every padded `nn.Conv2d` of `module` pads in `mode`
            (`"circular"` or `"zeros"`), and the hand pad of its `Downsample2D` layers is circular if `hand_pad`.

    The modules are not switched: their state (`get_conv_padding`, `padding_mode`, hooks) stays what it was, and
    outside the block, or on another thread, they compute exactly what that state says. Scopes nest (the inner one
    wins for the modules it names) and are restored on exit, by exception too.
    """
    modes = dict(_SCOPE.get())
    for setting in settings:
        if not (isinstance(setting, tuple) and len(setting) == 3 and isinstance(setting[0], nn.Module)):
            raise ValueError(f"`settings` must be (module, mode, hand_pad) triples, got {setting!r}.")
        module, mode, hand_pad = setting
        if not isinstance(hand_pad, bool):
            raise ValueError(f"`hand_pad` must be a bool, got {type(hand_pad).__name__}.")
        modes.update(_scope_modes(module, _check_mode(mode), hand_pad))
    token = _SCOPE.set(modes)
    try:
        yield
    finally:
        _SCOPE.reset(token)


def seamless_scope(target: Any, enabled: bool = True, components: Sequence[str] | None = None):
    """`make_seamless` for the calls inside a `with` block on this thread only, the modules left unswitched
    (`padding_scope`): what a pipeline shared by concurrent requests needs.

    ```py
    >>> with seamless_scope(pipe):
    ...     image = pipe(prompt).images[0]  # tiles; a call on another thread meanwhile pads as pipe's modules say
    ```

    Arguments as `make_seamless` (the same components are switched: text and image encoders are left alone).
    """
    if not isinstance(enabled, bool):
        raise ValueError(f"`enabled` must be a bool, got {type(enabled).__name__}.")
    mode = "circular" if enabled else "zeros"
    return padding_scope(*((module, mode, enabled) for _, module in _resolve_targets(target, components)))


def _hand_pad_is_circular(down: Downsample2D) -> bool:
    handle = getattr(down, _HOOK_ATTR, None)
    if handle is None:
        return False
    # Look the hook up on the current `conv` instead of trusting the handle alone: the handle goes stale when `conv`
    # is replaced (e.g. wrapped by PEFT) or when the hook was removed by someone else.
    return down.conv._forward_pre_hooks.get(handle.id) is _circular_hand_pad_hook


def _set_hand_pad(down: Downsample2D, circular: bool) -> None:
    if circular == _hand_pad_is_circular(down):
        # Idempotent: never stack a second hook.
        return
    handle = getattr(down, _HOOK_ATTR, None)
    if handle is not None:
        handle.remove()
    setattr(down, _HOOK_ATTR, down.conv.register_forward_pre_hook(_circular_hand_pad_hook) if circular else None)


def _set_conv_mode(conv: nn.Conv2d, mode: str) -> None:
    if mode != "zeros":
        # Non-zero modes pad with `_reversed_padding_repeated_twice`, which `__init__` derived from `padding`; keep it
        # consistent in case `padding` was reassigned after construction (zero mode never reads it).
        expected = _expected_reversed_padding(conv)
        if list(conv._reversed_padding_repeated_twice) != expected:
            conv._reversed_padding_repeated_twice = expected
    conv.padding_mode = mode
    if getattr(conv, _SCOPED_ATTR, False):
        return  # its forward reads the scope, then this mode
    if mode == "circular":
        conv._conv_forward = types.MethodType(_periodic_conv_forward, conv)
    else:
        conv.__dict__.pop("_conv_forward", None)  # back to the class's own


def _check_mode(mode: object) -> str:
    if mode not in CONV_PADDING_MODES:
        raise ValueError(f"`mode` must be one of {CONV_PADDING_MODES}, got {mode!r}.")
    return mode  # type: ignore[return-value]


def set_conv_padding(module: nn.Module, mode: ConvPaddingMode, hand_pad: bool | None = None) -> None:
    """Sets the padding of every 2D convolution in `module`, in place.

    Args:
        module (`nn.Module`):
            The model, searched recursively. Every `nn.Conv2d` (any subclass, so the base layers of LoRA / PEFT
            wrappers and their LoRA convolutions too) gets `padding_mode = mode`; convolutions without padding are left
            alone, since their result does not depend on the mode.
        mode (`str`):
            `"circular"` (periodic: the output tiles) or `"zeros"` (the usual padding).
        hand_pad (`bool`, *optional*):
            Whether the hand-written zero pad of diffusers' `Downsample2D` (`use_conv=True`, `padding=0`, as in the
            SD / SDXL VAE encoder) is made circular (`True`) or left constant (`False`). Defaults to
            `mode == "circular"`.

    Calling it twice is the same as calling it once: the hand-pad hook is never stacked.
    """
    if not isinstance(module, nn.Module):
        raise ValueError(f"`module` must be a torch.nn.Module, got {type(module).__name__}.")
    mode = _check_mode(mode)
    if hand_pad is None:
        hand_pad = mode == "circular"
    elif not isinstance(hand_pad, bool):
        raise ValueError(f"`hand_pad` must be a bool or None, got {type(hand_pad).__name__}.")
    for _, conv in _iter_convs(module):
        _set_conv_mode(conv, mode)
    for _, down in _iter_hand_pads(module):
        _set_hand_pad(down, hand_pad)


def get_conv_padding(module: nn.Module) -> dict[str, int]:
    """Counts the padding modes in `module`, for tests and debugging.

    Args:
        module (`nn.Module`): The model, searched recursively.

    Returns:
        `dict[str, int]`: `"circular"` and `"zeros"` (and any other `padding_mode` present, e.g. `"reflect"`): the
        number of padded `nn.Conv2d` in each mode; `"unpadded"`: convolutions without padding (mode irrelevant, left
        alone by `set_conv_padding`); `"circular_hand_pads"` / `"constant_hand_pads"`: hand-padding `Downsample2D`
        layers whose pad is circular / still zeros.
    """
    if not isinstance(module, nn.Module):
        raise ValueError(f"`module` must be a torch.nn.Module, got {type(module).__name__}.")
    counts = {"circular": 0, "zeros": 0}
    for _, conv in _iter_convs(module):
        counts[conv.padding_mode] = counts.get(conv.padding_mode, 0) + 1
    counts["unpadded"] = len(_iter_unpadded_convs(module))
    hand_pads = [_hand_pad_is_circular(down) for _, down in _iter_hand_pads(module)]
    counts["circular_hand_pads"] = sum(hand_pads)
    counts["constant_hand_pads"] = len(hand_pads) - sum(hand_pads)
    return counts


def _resolve_targets(target: object, components: Sequence[str] | None) -> list[tuple[str, nn.Module]]:
    """The `(component name, module)` pairs to switch; the name is `""` when `target` is a module."""
    if isinstance(target, nn.Module):
        if components is not None:
            raise ValueError("`components` can only be given when `target` is a pipeline, not an nn.Module.")
        return [("", target)]
    available = getattr(target, "components", None)
    if not isinstance(available, Mapping):
        raise ValueError(
            "`target` must be a torch.nn.Module or a pipeline with a `components` dict (e.g. a diffusers "
            f"DiffusionPipeline), got {type(target).__name__}."
        )
    if components is None:
        return [
            (name, value)
            for name, value in available.items()
            if isinstance(value, nn.Module) and not name.startswith(_SKIPPED_COMPONENT_PREFIXES)
        ]
    if isinstance(components, str) or not isinstance(components, Sequence):
        raise ValueError(f"`components` must be a sequence of component names, got {components!r}.")
    selected = []
    for name in components:
        if name not in available:
            raise ValueError(f"`components` names {name!r}, which is not a component of `target` ({list(available)}).")
        if not isinstance(available[name], nn.Module):
            raise ValueError(
                f"`components` names {name!r}, which is a {type(available[name]).__name__}, not an nn.Module."
            )
        selected.append((name, available[name]))
    return selected


class make_seamless:
    """Makes a model or pipeline tile by padding its convolutions circularly; a function and a context manager.

    The switch happens in place when the object is constructed, so a plain call works:

    ```py
    >>> make_seamless(pipe)  # from now on, pipe's UNet and VAE pad circularly
    >>> make_seamless(pipe, enabled=False)  # back to zero padding
    ```

    As a context manager it restores, on exit, the exact state every convolution and hand pad had before (so nested
    uses unwind correctly, and a model that was circular already stays circular):

    ```py
    >>> with make_seamless(pipe):
    ...     image = pipe(prompt).images[0]
    ```

    Args:
        target (`nn.Module` or pipeline):
            A model, or anything with a `components` dict (a diffusers `DiffusionPipeline`). For a pipeline every
            `nn.Module` component is switched (UNet, VAE, ControlNet(s), transformer...) except those whose names
            start with `text_encoder`, `image_encoder` or `safety_checker`.
        enabled (`bool`, defaults to `True`):
            `True` switches to circular padding (convolutions and `Downsample2D` hand pads), `False` to zeros.
        components (`Sequence[str]`, *optional*):
            For a pipeline, the names of the components to switch (explicit names are switched even if they would be
            skipped by default).

    Attributes:
        changed_convs (`list[str]`): Qualified names (`"vae.encoder.conv_in"`) of the convolutions whose mode changed.
        changed_hand_pads (`list[str]`): Qualified names of the `Downsample2D` layers whose hand pad changed.

    Nested context managers must exit in reverse order of entry (as `with` statements do).
    """

    def __init__(self, target: Any, enabled: bool = True, components: Sequence[str] | None = None):
        if not isinstance(enabled, bool):
            raise ValueError(f"`enabled` must be a bool, got {type(enabled).__name__}.")
        self.enabled = enabled
        targets = _resolve_targets(target, components)
        self._target_name = type(target).__name__
        self.components: list[str] = [name for name, _ in targets if name]
        mode = "circular" if enabled else "zeros"

        # Snapshot before switching; a module shared by two components is recorded (and named) once.
        self._conv_states: list[tuple[nn.Conv2d, str]] = []
        self._hand_pad_states: list[tuple[Downsample2D, bool]] = []
        self.changed_convs: list[str] = []
        self.changed_hand_pads: list[str] = []
        seen: set[int] = set()
        for component, module in targets:
            prefix = f"{component}." if component else ""
            for name, conv in _iter_convs(module):
                if id(conv) in seen:
                    continue
                seen.add(id(conv))
                self._conv_states.append((conv, conv.padding_mode))
                if conv.padding_mode != mode:
                    self.changed_convs.append(prefix + name)
            for name, down in _iter_hand_pads(module):
                if id(down) in seen:
                    continue
                seen.add(id(down))
                was_circular = _hand_pad_is_circular(down)
                self._hand_pad_states.append((down, was_circular))
                if was_circular != enabled:
                    self.changed_hand_pads.append(prefix + name)

        for conv, _ in self._conv_states:
            _set_conv_mode(conv, mode)
        for down, _ in self._hand_pad_states:
            _set_hand_pad(down, enabled)
        self._restored = False

    @property
    def changed(self) -> list[str]:
        """Everything this call changed: the convolutions, then the hand pads (suffixed `" (hand pad)"`)."""
        return self.changed_convs + [f"{name} (hand pad)" for name in self.changed_hand_pads]

    @property
    def num_convs_switched(self) -> int:
        return len(self.changed_convs)

    @property
    def num_hand_pads_switched(self) -> int:
        return len(self.changed_hand_pads)

    def restore(self) -> None:
        """Puts every convolution and hand pad back in the state it had before this call; later calls do nothing."""
        if self._restored:
            return
        for conv, previous_mode in self._conv_states:
            _set_conv_mode(conv, previous_mode)
        for down, was_circular in self._hand_pad_states:
            _set_hand_pad(down, was_circular)
        self._restored = True

    def __enter__(self) -> make_seamless:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.restore()

    def __repr__(self) -> str:
        where = f"components={self.components}" if self.components else self._target_name
        state = ", restored" if self._restored else ""
        return (
            f"make_seamless({where}, enabled={self.enabled}, convs_switched={self.num_convs_switched}, "
            f"hand_pads_switched={self.num_hand_pads_switched}{state})"
        )
