"""The package's layers, read from its imports: a module imports only from its own layer or the layers below it, no
module imports another module's private names, and the app never goes through the command line.

Layers, bottom to top (README, "Architecture"):

    physics, utils, models, maps  <  io  <  materials, procedural, examples  <  pipelines, loading
    <  data, evaluation  <  training  <  cli  <  demo, app.py

Every import counts, function-local ones included (a lazy import still makes the dependency).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "chord_pipeline"

LAYERS: tuple[tuple[str, ...], ...] = (
    ("utils",),  # no physics, no diffusers
    ("physics", "maps"),
    ("models",),  # networks and module surgery: seamless padding, sub-pixel upsampling, the official layout
    ("io",),
    ("materials", "procedural", "examples"),  # a material, its previews, tiling, exports; procedural materials
    ("pipelines", "loading"),
    ("data", "evaluation"),
    ("training",),
    ("cli", "__main__"),
)
APP_LAYER = len(LAYERS)  # demo/ and app.py


@dataclass(frozen=True)
class Import:
    module: str  # the importing module
    target: str  # the imported module (for `from x import y`: x, or x.y when y is a module)
    names: tuple[str, ...]
    line: int


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO_ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def source_files() -> list[Path]:
    files = sorted((REPO_ROOT / PACKAGE).rglob("*.py")) + sorted((REPO_ROOT / "demo").rglob("*.py"))
    return [*files, REPO_ROOT / "app.py"]


def is_module(dotted: str) -> bool:
    """Whether a dotted name is a module or package of this repository (`from x import y` may import module y)."""
    path = REPO_ROOT.joinpath(*dotted.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def imports_of(path: Path, module: str | None = None) -> list[Import]:
    """The package's and demo's imports in one file (`module`: its dotted name, by default from its path)."""
    module = module or module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            found.extend(Import(module, alias.name, (), node.lineno) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = tuple(alias.name for alias in node.names)
            submodules = [name for name in names if is_module(f"{target}.{name}")]
            found.extend(Import(module, f"{target}.{name}", (), node.lineno) for name in submodules)
            rest = tuple(name for name in names if name not in submodules)
            if rest:
                found.append(Import(module, target, rest, node.lineno))
    return [item for item in found if item.target.split(".")[0] in (PACKAGE, "demo")]


def layer_of(module: str) -> int | None:
    """The layer of a module of the package, demo/ or app.py; `None` for the package root (the public facade)."""
    parts = module.split(".")
    if parts[0] in ("demo", "app"):
        return APP_LAYER
    if len(parts) == 1:
        return None
    for index, names in enumerate(LAYERS):
        if parts[1] in names:
            return index
    raise AssertionError(f"{module} is in no layer: add its folder to LAYERS (and to the README's Architecture)")


ALL_IMPORTS = [item for path in source_files() for item in imports_of(path)]


def test_every_module_has_a_layer() -> None:
    for path in source_files():
        layer_of(module_name(path))


def test_imports_point_down() -> None:
    upward = []
    for item in ALL_IMPORTS:
        source, target = layer_of(item.module), layer_of(item.target)
        if source is None:
            continue
        if target is None:
            upward.append(f"{item.module}:{item.line} imports the package root ({item.names}); import the module")
        elif target > source:
            upward.append(f"{item.module}:{item.line} imports {item.target} (layer {target} > {source})")
    assert not upward, "imports from a higher layer:\n" + "\n".join(upward)


def test_no_private_names_cross_modules() -> None:
    crossing = [
        f"{item.module}:{item.line} imports {name} from {item.target}"
        for item in ALL_IMPORTS
        for name in item.names
        if name.startswith("_") and not name.startswith("__") and item.target != item.module
    ]
    assert not crossing, "private names imported from another module:\n" + "\n".join(crossing)


def test_the_app_never_imports_the_command_line() -> None:
    through_cli = [
        f"{item.module}:{item.line} imports {item.target}"
        for item in ALL_IMPORTS
        if layer_of(item.module) == APP_LAYER and item.target.startswith(f"{PACKAGE}.cli")
    ]
    assert not through_cli, "demo/ must use the library (chord_pipeline.loading), not the CLI:\n" + "\n".join(
        through_cli
    )


def alias_reason(path: Path) -> str | None:
    """Why the module at `path` is an alias of another (a module that only re-exports names defined elsewhere, or
    that answers old names with a deprecation warning), or None. Nothing released needs an alias."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    body = [node for node in tree.body if not (isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant))]
    for node in body:
        if (
            isinstance(node, ast.FunctionDef)
            and node.name == "__getattr__"
            and "DeprecationWarning" in ast.unparse(node)
        ):
            return "answers old names with a DeprecationWarning"
    if path.name != "__init__.py" and body:
        own = [
            node
            for node in body
            if not isinstance(node, (ast.Import, ast.ImportFrom))
            and not (isinstance(node, ast.Assign) and [ast.unparse(t) for t in node.targets] == ["__all__"])
            and not (isinstance(node, ast.Expr) and "warn" in ast.unparse(node))
        ]
        if not own:
            return "only re-exports names defined elsewhere"
    return None


def test_no_module_is_an_alias() -> None:
    aliases = [f"{module_name(path)}: {why}" for path in source_files() if (why := alias_reason(path))]
    assert not aliases, "alias modules (import from the real home instead):\n" + "\n".join(aliases)


def test_the_alias_check_finds_both_kinds(tmp_path: Path) -> None:
    reexport = tmp_path / "old.py"
    reexport.write_text('"""Old home."""\nfrom .new import thing\n\n__all__ = ["thing"]\n')
    moved = tmp_path / "moved.py"
    moved.write_text("def __getattr__(name):\n    import warnings\n    warnings.warn('x', DeprecationWarning)\n")
    real = tmp_path / "real.py"
    real.write_text("from .new import thing\n\nVALUE = thing()\n")
    assert alias_reason(reexport) and alias_reason(moved) and alias_reason(real) is None


def test_the_checker_sees_an_upward_and_a_private_import(tmp_path: Path) -> None:
    """The rules above can fail: a module written to break both is caught by the same reading."""
    probe = tmp_path / "probe.py"
    probe.write_text("from ..cli.common import UsageError\nfrom .render import _private\n", encoding="utf-8")
    items = imports_of(probe, f"{PACKAGE}.physics.probe")
    physics, cli = layer_of(f"{PACKAGE}.physics"), layer_of(f"{PACKAGE}.cli")
    assert [(layer_of(i.module), layer_of(i.target)) for i in items] == [(physics, cli), (physics, physics)]
    assert items[1].names == ("_private",) and items[1].target == f"{PACKAGE}.physics.render"


LAYER_PAIRS = [(low, high) for high in range(len(LAYERS)) for low in range(high)]


@pytest.mark.parametrize("low, high", LAYER_PAIRS, ids=lambda index: "-".join(LAYERS[index]))
def test_an_import_from_any_higher_layer_is_caught(tmp_path: Path, low: int, high: int) -> None:
    """For every pair of layers, a module of the lower one importing the higher one (at module level or inside a
    function, where an import would only dodge a cycle) is an upward import."""
    target = f"{PACKAGE}.{LAYERS[high][0]}"
    probe = tmp_path / "probe.py"
    probe.write_text(f"import {target}\n\n\ndef lazy():\n    import {target}\n", encoding="utf-8")
    items = imports_of(probe, f"{PACKAGE}.{LAYERS[low][0]}.probe")
    assert [(layer_of(i.module), layer_of(i.target)) for i in items] == [(low, high), (low, high)]


def type_checking_lines(path: Path) -> set[int]:
    """The lines of a file's `if TYPE_CHECKING:` blocks (imports for annotations only: never run)."""
    lines: set[int] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            lines.update(range(node.body[0].lineno, node.body[-1].end_lineno + 1))
    return lines


def import_graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports when it runs (anywhere in it, not for annotations only),
    submodules resolved to their files."""
    graph: dict[str, set[str]] = {}
    skipped = {module_name(path): type_checking_lines(path) for path in source_files()}
    for item in ALL_IMPORTS:
        if item.line in skipped.get(item.module, ()):
            continue
        target = item.target
        while target and not is_module(target):
            target = target.rpartition(".")[0]
        if target and target != item.module:
            graph.setdefault(item.module, set()).add(target)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of `graph` (its modules in order), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_the_drawing_of_the_package_has_no_cycle() -> None:
    """No module imports, through any chain of imports (lazy ones inside functions included), itself."""
    graph = {module: {t for t in targets if t.split(".")[0] == PACKAGE} for module, targets in import_graph().items()}
    # A package's __init__ that lists its modules is not a cycle with them.
    graph = {m: {t for t in ts if not (m.startswith(t + ".") and is_module(t))} for m, ts in graph.items()}
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_the_cycle_check_finds_one() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}}) is None


def external_imports_of(path: Path) -> set[str]:
    """The top-level names of the third-party modules a file imports (anywhere in it)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            found.add(node.module.split(".")[0])
    return found


def test_utils_imports_no_diffusion_library() -> None:
    """The bottom layer is what any part may use without paying for diffusers or transformers (seconds to import)."""
    heavy = {"diffusers", "transformers", "accelerate", "peft"}
    found = {
        module_name(path): sorted(external_imports_of(path) & heavy)
        for path in sorted((REPO_ROOT / PACKAGE / "utils").rglob("*.py"))
    }
    assert not {module: names for module, names in found.items() if names}
