"""Prompts for texture generation with SDXL in the form Chord expects: flat, top-down, tileable, lit from the top-left.

Chord's estimator was trained on textures rendered under one directional light from the top-left, seen top-down with
an orthographic camera; the classic estimator assumes the same light by default. The template asks SDXL for exactly
that, and the negative prompt pushes away what breaks the estimation (perspective, cast shadows of objects, text,
vignetting, visible seams and borders).
"""

from __future__ import annotations

__all__ = ["DEFAULT_NEGATIVE_PROMPT", "TEXTURE_PROMPT_TEMPLATE", "build_prompt"]

TEXTURE_PROMPT_TEMPLATE = (
    "texture of {subject}, seamless tileable PBR material texture, top-down orthographic view, flat surface filling "
    "the frame, evenly lit by a single directional light from the top-left, physically based, high detail, 4k"
)

DEFAULT_NEGATIVE_PROMPT = (
    "perspective, vanishing point, horizon, tilted camera, 3d render of an object, shadows of objects, cast shadows, "
    "people, hands, text, letters, logo, watermark, signature, frame, border, vignette, seams, visible tiling "
    "lines, lens flare, specular hotspot, depth of field, blurry, low resolution, jpeg artifacts"
)

_PLACEHOLDER = "{subject}"


def build_prompt(subject: str, template: str = TEXTURE_PROMPT_TEMPLATE) -> str:
    """Fills `template` with `subject` (e.g. `"weathered oak planks"`).

    Args:
        subject (`str`): What the texture shows; surrounding whitespace is stripped.
        template (`str`, defaults to `TEXTURE_PROMPT_TEMPLATE`): A prompt holding the placeholder `{subject}` (other
            braces are kept as they are).

    Raises:
        ValueError: naming `prompt` if `subject` is not a string or is empty / whitespace, naming `template` if the
            template is not a string or lacks `{subject}`.
    """
    if not isinstance(subject, str) or not subject.strip():
        raise ValueError(f"`prompt` must be a non-empty string (the texture's subject), got {subject!r}.")
    if not isinstance(template, str) or _PLACEHOLDER not in template:
        raise ValueError(f"`template` must be a string containing {_PLACEHOLDER!r}, got {template!r}.")
    # `str.replace`, not `str.format`: a template may hold other braces (e.g. prompt-weighting syntax).
    return template.replace(_PLACEHOLDER, subject.strip())
