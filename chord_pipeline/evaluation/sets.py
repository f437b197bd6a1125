"""The benchmark's test sets by name: the procedural test set, the materials of unseen kinds, or both.

- `"procedural"`: every procedural family at the held-out seeds (`procedural_test_set`);
- `"unseen"`: materials of kinds no procedural family makes (`unseen_test_set`), a test of generalisation;
- `"all"`: both, the procedural materials first.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..materials import Material
from ..procedural import FAMILIES
from .benchmark import TEST_SEEDS, check_names, procedural_test_set
from .unseen import UNSEEN_KINDS, unseen_test_set

TEST_SETS: tuple[str, ...] = ("procedural", "unseen", "all")


def set_groups(test_set: str) -> tuple[str, ...]:
    """The names a test set is made of: procedural families, unseen kinds, or both (families first)."""
    if test_set not in TEST_SETS:
        raise ValueError(f"`test_set` must be one of {TEST_SETS}, got {test_set!r}.")
    families = tuple(FAMILIES) if test_set in ("procedural", "all") else ()
    kinds = tuple(UNSEEN_KINDS) if test_set in ("unseen", "all") else ()
    return families + kinds


def benchmark_materials(
    test_set: str = "procedural",
    size: int = 256,
    seeds: Sequence[int] = TEST_SEEDS,
    groups: Sequence[str] | None = None,
) -> list[tuple[str, Material]]:
    """The `(name, material)` pairs of a test set.

    Args:
        test_set: `"procedural"`, `"unseen"` or `"all"` (see the module docstring).
        size: Map size in pixels (square), at least 16.
        seeds: Material seeds (distinct, non-negative).
        groups: Procedural families and/or unseen kinds to keep (default: all those of the test set); each must
            belong to the test set.

    Returns:
        The procedural materials (`<family>_<seed>`), then the unseen ones (`<kind>_<seed>`).
    """
    groups = check_names(groups, set_groups(test_set), "groups")
    families = [group for group in groups if group not in UNSEEN_KINDS]
    kinds = [group for group in groups if group in UNSEEN_KINDS]
    materials = procedural_test_set(size, seeds, families) if families else []
    return materials + (unseen_test_set(size, seeds, kinds) if kinds else [])
