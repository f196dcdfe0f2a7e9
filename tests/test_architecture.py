"""The import rule of docs/architecture.md, checked on the source (no module is imported here):

- no module imports from a layer above its own (foundation < core < envs < runs < report <
  reproduction < command);
- the modules' import graph (imports inside functions included) has no cycle;
- an import inside a function carries a comment on its line that says why;
- no module imports another module's private (underscore) names.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Layers, lowest first: a module may import from its own layer and the layers below it.
LAYERS = {
    "foundation": 0,
    "core": 1,
    "envs": 2,
    "runs": 3,
    "report": 4,
    "reproduction": 5,
    "command": 6,
}
FOUNDATION = {"mgap_jax.runtime", "mgap_jax.config", "mgap_jax.atomic", "mgap_jax.configs"}
COMMAND = {"mgap_jax", "mgap_jax.api", "mgap_jax.cli", "mgap_jax.__main__"}


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted((ROOT / "mgap_jax").rglob("*.py")) + sorted((ROOT / "envs").glob("*.py")):
        if path.parts[-2] == "envs" and path.parent == ROOT / "envs":
            parts = ["mgap_jax", "envs", path.stem]
        else:
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def layer(module: str) -> int:
    if module in COMMAND:
        return LAYERS["command"]
    if module in FOUNDATION:
        return LAYERS["foundation"]
    parts = module.split(".")
    if len(parts) >= 2 and parts[1] in LAYERS:
        return LAYERS[parts[1]]
    raise AssertionError(f"{module}: in no layer of docs/architecture.md")


def _resolve(module: str, node: ast.ImportFrom | ast.Import) -> list[tuple[str, str | None]]:
    """(imported mgap_jax module, imported name or None) for each name of an import."""
    out = []
    if isinstance(node, ast.Import):
        for alias in node.names:
            out.append((alias.name, None))
    else:
        base = node.module or ""
        if node.level:
            package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
            for _ in range(node.level - 1):
                package = package.rpartition(".")[0]
            base = f"{package}.{base}" if base else package
        for alias in node.names:
            candidate = f"{base}.{alias.name}"
            out.append((candidate, None) if candidate in MODULES else (base, alias.name))
    resolved = []
    for target, name in out:
        while target and target not in MODULES and "." in target:
            target = target.rpartition(".")[0]
        if target in MODULES and target.startswith("mgap_jax"):
            resolved.append((target, name))
    return resolved


def _imports() -> list[tuple[str, str, str | None, ast.AST, bool]]:
    """(importer, imported, name, node, inside a function) for every import of the package."""
    out = []
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        inner = set()
        for function in ast.walk(tree):
            if isinstance(function, ast.FunctionDef | ast.AsyncFunctionDef):
                inner.update(id(n) for n in ast.walk(function)
                             if isinstance(n, ast.Import | ast.ImportFrom))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                targets = _resolve(module, node) or [(None, None)]
                for target, name in targets:
                    out.append((module, target, name, node, id(node) in inner))
    return out


IMPORTS = _imports()


def test_every_module_is_in_a_layer():
    assert len(MODULES) > 40  # the whole package was found
    for module in MODULES:
        layer(module)


def test_no_module_imports_from_a_layer_above_its_own():
    upward = sorted(f"{a} ({_name_of(layer(a))}) imports {b} ({_name_of(layer(b))})"
                    for a, b, _, _, _ in IMPORTS if b is not None and a != b
                    and layer(b) > layer(a))
    assert not upward, "\n".join(upward)


def _name_of(level: int) -> str:
    return next(k for k, v in LAYERS.items() if v == level)


def test_the_import_graph_has_no_cycle():
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for a, b, _, _, _ in IMPORTS:
        # a package's __init__ importing its own submodules is how a package exposes them
        if b is not None and a != b and not b.startswith(a + "."):
            graph[a].add(b)
    state: dict[str, int] = {}
    cycles = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [])
    assert not cycles, "\n".join(cycles)


def test_imports_inside_functions_say_why():
    silent = []
    for module, _, _, node, inside in IMPORTS:
        if not inside:
            continue
        line = MODULES[module].read_text().splitlines()[node.lineno - 1]
        if "#" not in line:
            silent.append(f"{MODULES[module].relative_to(ROOT)}:{node.lineno}: {line.strip()}")
    assert not sorted(set(silent)), "\n".join(sorted(set(silent)))


def test_no_private_names_cross_modules():
    private = sorted({f"{MODULES[a].relative_to(ROOT)}:{node.lineno}: {name} from {b}"
                      for a, b, name, node, _ in IMPORTS
                      if b is not None and b != a and name and name.startswith("_")
                      and not name.startswith("__")})
    assert not private, "\n".join(private)


@pytest.mark.parametrize("path", sorted(p.relative_to(ROOT) for p in MODULES.values()))
def test_no_private_attribute_of_another_module(path):
    """``module._name`` where ``module`` is an imported mgap_jax module."""
    source = (ROOT / path).read_text()
    tree = ast.parse(source)
    me = next(m for m, p in MODULES.items() if p == ROOT / path)
    aliases = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom | ast.Import):
            for alias in node.names:
                for target, name in _resolve(me, node):
                    if name is None and target.endswith(alias.name.split(".")[-1]):
                        aliases[alias.asname or alias.name.split(".")[-1]] = target
    found = sorted({f"{path}:{n.lineno}: {n.value.id}.{n.attr}" for n in ast.walk(tree)
                    if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
                    and n.value.id in aliases and aliases[n.value.id] != me
                    and n.attr.startswith("_") and not n.attr.startswith("__")})
    assert not found, "\n".join(found)
