"""The package's shape: layered imports without cycles, no private names across layers, small modules."""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
# Where each import name lives (``sb3_xdomain.envs`` and ``sb3_xdomain.hyperparams`` are top-level folders).
FOLDERS = {"sb3_xdomain": ROOT / "sb3_xdomain", "sb3_xdomain.envs": ROOT / "envs",
           "sb3_xdomain.hyperparams": ROOT / "hyperparams"}
# Lower layers never import higher ones. The package root is the public facade over the library.
LAYERS = {
    "sb3_xdomain.hyperparams": 0,
    "sb3_xdomain.envs": 0,
    "sb3_xdomain.common": 1,
    "sb3_xdomain.learners": 2,
    "sb3_xdomain.knowledge": 3,
    "sb3_xdomain.cdpgella": 4,
    "sb3_xdomain.zoo": 5,
    "sb3_xdomain": 5,
    "sb3_xdomain.experiments": 6,
    "sb3_xdomain.benchmarks": 6,
}
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80


def _modules() -> dict[str, pathlib.Path]:
    modules = {}
    for package, folder in FOLDERS.items():
        for path in folder.rglob("*.py"):
            parts = [p for p in path.relative_to(folder).with_suffix("").parts if p != "__init__"]
            modules[".".join([package, *parts])] = path
    return modules


MODULES = _modules()


def _imports(name: str, path: pathlib.Path) -> set[str]:
    """Every module of the package ``name`` imports, anywhere in it (type-checking and function-level included)."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
            # ``from package import module`` imports the module; ``from module import name`` the module.
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base for alias in node.names]
        else:
            continue
        found.update(target for target in targets if target in MODULES and target != name)
    return found


def _layer(name: str) -> int:
    best = max((prefix for prefix in LAYERS if name == prefix or name.startswith(prefix + ".")), key=len)
    return LAYERS[best]


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def test_imports_go_down_the_layers():
    upward = [f"{module} (layer {_layer(module)}) imports {target} (layer {_layer(target)})"
              for module, targets in GRAPH.items() for target in targets if _layer(target) > _layer(module)]
    assert not upward, "\n".join(upward)


def test_imports_have_no_cycle():
    state: dict[str, int] = {}
    cycles = []

    def visit(module: str, stack: list[str]) -> None:
        state[module] = 1
        for target in sorted(GRAPH[module]):
            if state.get(target) == 1:
                cycles.append(" -> ".join([*stack[stack.index(target):], target]))
            elif target not in state:
                visit(target, [*stack, target])
        state[module] = 2

    for module in sorted(GRAPH):
        if module not in state:
            visit(module, [module])
    assert not cycles, "\n".join(cycles)


def _private_uses(path: pathlib.Path) -> list[str]:
    uses = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("sb3_xdomain"):
            uses += [f"{path.name}:{node.lineno} imports {node.module}.{alias.name}" for alias in node.names
                     if alias.name.startswith("_")]
        elif (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
              and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))):
            uses.append(f"{path.name}:{node.lineno} uses {ast.unparse(node)}")
    return uses


@pytest.mark.parametrize("folder", ["experiments", "benchmarks"])
def test_experiments_and_benchmarks_use_public_names_only(folder):
    uses = [use for path in sorted((ROOT / "sb3_xdomain" / folder).rglob("*.py")) for use in _private_uses(path)]
    assert not uses, "\n".join(uses)


def test_modules_and_functions_are_small():
    too_long = []
    for name, path in MODULES.items():
        text = path.read_text()
        if len(text.splitlines()) > MAX_MODULE_LINES:
            too_long.append(f"module {name}: {len(text.splitlines())} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = node.end_lineno - node.lineno + 1  # type: ignore[operator]
                if length > MAX_FUNCTION_LINES:
                    too_long.append(f"function {name}.{node.name}: {length} lines")
    assert not too_long, "\n".join(too_long)


def test_the_checks_see_the_package():
    # The tests above would pass vacuously on an empty graph.
    assert "sb3_xdomain.cdpgella.cdpgella" in GRAPH
    assert "sb3_xdomain.knowledge.knowledge_base" in GRAPH["sb3_xdomain.cdpgella.cdpgella"] or any(
        t.startswith("sb3_xdomain.knowledge") for t in GRAPH["sb3_xdomain.cdpgella.cdpgella"]
    )
    assert _layer("sb3_xdomain.experiments.protocol") > _layer("sb3_xdomain.cdpgella.cdpgella")


def test_no_free_function_reaches_into_a_model():
    # What works on a model's private state is a method of the model (or of one of its mixins), not a function that
    # takes it as an argument (issue 20).
    reaches = []
    for name, path in MODULES.items():
        for node in ast.parse(path.read_text()).body:
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            arguments = {arg.arg for arg in [*node.args.posonlyargs, *node.args.args, *node.args.kwonlyargs]}
            for inner in ast.walk(node):
                if (isinstance(inner, ast.Attribute) and isinstance(inner.value, ast.Name)
                        and inner.value.id in arguments & {"model", "algorithm", "agent"}
                        and inner.attr.startswith("_") and not inner.attr.startswith("__")):
                    reaches.append(f"{name}.{node.name}: {inner.value.id}.{inner.attr}")
    assert not reaches, "\n".join(reaches)
