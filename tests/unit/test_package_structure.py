"""The package's shape (issue 9): an ast walk over splitsearch/ that counts function-local imports.

No import cycle between modules or between folders; folders import only those to their left in
base → design → powertrain → screen, sim → dp → study → cli (dp may import sim, never the
reverse); no function-local import of the package's own modules; no module over 500 lines, no
function over 100 lines."""

import ast
from pathlib import Path

import pytest

PACKAGE = "splitsearch"
LAYERS = {"base": 0, "design": 1, "powertrain": 2, "screen": 3, "sim": 3, "dp": 4, "study": 5, "cli": 6}
ALLOWED_SAME_LAYER = {("dp", "sim")}  # the DP's rule-based trajectory uses the rule-based controller


def _modules(root: Path) -> dict[str, Path]:
    out = {}
    for path in sorted((root / PACKAGE).rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(path: Path, name: str, modules: dict) -> list[tuple[str, bool, int]]:
    """(imported module, inside a function, line) for every import of the package's own modules."""
    tree = ast.parse(path.read_text())
    is_pkg = path.name == "__init__.py"
    found = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            local = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            targets = []
            if isinstance(child, ast.Import):
                targets = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    anchor = name.split(".") if is_pkg else name.split(".")[:-1]
                    anchor = anchor[: len(anchor) - (child.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in child.names]
            for t in targets:
                if t == PACKAGE or t.startswith(PACKAGE + "."):
                    while t not in modules and "." in t:
                        t = t.rsplit(".", 1)[0]
                    found.append((t, in_function, child.lineno))
            visit(child, local)

    visit(tree, False)
    return found


def _folder(module: str) -> str:
    parts = module.split(".")
    if len(parts) == 1 or (len(parts) == 2 and parts[1] not in LAYERS):
        return "cli" if module.endswith(".cli") or module.endswith(".__main__") else "base"
    return parts[1]


@pytest.fixture(scope="module")
def graph(repo_root):
    modules = _modules(repo_root)
    return modules, {name: _imports(path, name, modules) for name, path in modules.items()}


def _cycles(edges: dict[str, set]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in list(edges):
        if v not in index:
            strong(v)
    return out


def test_no_import_cycle_between_modules(graph):
    _, imports = graph
    edges = {m: {t for t, _, _ in found if t != m and not m.startswith(t + ".")} for m, found in imports.items()}
    assert _cycles(edges) == []


def test_folders_import_only_to_their_left_and_have_no_cycle(graph):
    _, imports = graph
    edges, wrong = {}, []
    for module, found in imports.items():
        a = _folder(module)
        for target, _, line in found:
            b = _folder(target)
            if a == b:
                continue
            edges.setdefault(a, set()).add(b)
            if LAYERS[b] > LAYERS[a] or (LAYERS[b] == LAYERS[a] and (a, b) not in ALLOWED_SAME_LAYER):
                wrong.append(f"{module}:{line} imports {target} ({a} -> {b})")
    assert wrong == []
    assert _cycles(edges) == []


def test_no_function_local_import_of_the_package(graph):
    _, imports = graph
    local = [f"{m}:{line} {t}" for m, found in imports.items() for t, inside, line in found if inside]
    assert local == []


def test_no_module_over_500_lines_and_no_function_over_100(graph):
    modules, _ = graph
    long_modules, long_functions = [], []
    for name, path in modules.items():
        text = path.read_text()
        if len(text.splitlines()) > 500:
            long_modules.append(name)
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > 100:
                long_functions.append(f"{name}.{node.name} ({node.end_lineno - node.lineno + 1} lines)")
    assert long_modules == [] and long_functions == []


def test_the_walk_sees_the_imports(graph):
    """The checks above can fail: the walk finds the known upward-free imports of the layers."""
    _, imports = graph
    assert ("splitsearch.sim.controllers", False) in {(t, i) for t, i, _ in imports["splitsearch.dp.rule_based"]}
    assert ("splitsearch.powertrain.step", False) in {(t, i) for t, i, _ in imports["splitsearch.screen.drivability"]}
    assert _cycles({"a": {"b"}, "b": {"a"}}) == [["a", "b"]]
