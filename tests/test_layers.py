"""The package's layout is its architecture: imports only go down the layers, with no cycle,
counting function-local imports too; the model layer imports only torch, numpy and the
standard library; the deployment and study layers never import the training stack."""
import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "popsan_lite"
# layer of each subpackage or top-level module; a module may import only from lower layers or its own
LAYER = {"version": 0, "snn": 1, "rl": 2, "neuromorphic": 2, "study": 3, "commands": 4, "quickstart": 4, "site": 4, "exercises": 3,
         "cli": 5, "__main__": 6, "__init__": 6}
NEVER = {"neuromorphic": {"rl", "study", "commands"}, "snn": {"rl", "neuromorphic", "study", "commands"}}
MODEL_LAYER_ALLOWED = {"torch", "numpy", "math", "time", "__future__"}
# study modules that are domain code (act on networks and arrays, never on run folders or training)
DOMAIN = {"study.conversion", "study.analysis"}


def modules():
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        name = ".".join(rel.parts)
        yield (name[: -len(".__init__")] if name.endswith(".__init__") else name), path


def imports(name, path):
    """(internal module names, top-level external packages) imported anywhere in the file."""
    internal, external = set(), set()
    if name == "__init__":  # the package's own __init__
        pkg_parts = []
    else:
        pkg_parts = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg_parts[: len(pkg_parts) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
                for alias in node.names:
                    full = f"{target}.{alias.name}" if target else alias.name
                    internal.add(full if (ROOT / (full.replace(".", "/") + ".py")).exists()
                                 or (ROOT / full.replace(".", "/")).is_dir() else target)
            elif node.module and node.module.startswith("popsan_lite"):
                internal.add(node.module[len("popsan_lite."):])
            else:
                external.add((node.module or "").split(".")[0])
        elif isinstance(node, ast.Import):
            for alias in node.names:
                external.add(alias.name.split(".")[0])
    return {m for m in internal if m and m != name}, external


GRAPH = {name: imports(name, path) for name, path in modules()}


def layer(module):
    return LAYER[module.split(".")[0]]


@pytest.mark.parametrize("name", sorted(GRAPH))
def test_imports_only_go_down(name):
    internal, external = GRAPH[name]
    top = name.split(".")[0]
    for target in internal:
        if target.split(".")[0] == top and top in ("snn", "rl", "neuromorphic", "study"):
            continue  # within one layer: checked for cycles below
        assert layer(target) < layer(name), f"{name} imports {target}, which is not below it"
        assert target.split(".")[0] not in NEVER.get(top, ()), f"{name} imports {target}"
    if name in DOMAIN:
        assert all(t.split(".")[0] == "snn" for t in internal), f"{name} is domain code but imports {internal}"
    if top == "snn":
        stdlib = set(sys.stdlib_module_names)
        extra = {e for e in external if e not in MODEL_LAYER_ALLOWED and e not in stdlib}
        assert not extra, f"the model layer imports {extra}"


def test_no_import_cycle():
    internal = {name: {t for t in GRAPH[name][0] if t in GRAPH} for name in GRAPH}
    state = {}

    def visit(v, path):
        state[v] = 1
        for w in internal[v]:
            assert state.get(w) != 1, "import cycle: " + " -> ".join(path[path.index(w):] + [v, w]) if w in path else w
            if w not in state:
                visit(w, path + [v])
        state[v] = 2
    for v in internal:
        if v not in state:
            visit(v, [])
