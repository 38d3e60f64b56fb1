"""The package's own imports: no module imports the package's face (`lfdvr/__init__.py`)
from inside the package, nothing outside the command line (`lfdvr/cli/`) imports it, and
the modules' top-level imports hold no circle."""

from __future__ import annotations

import ast
import pathlib

SRC = pathlib.Path(__file__).resolve().parents[1] / "src" / "lfdvr"


def modules():
    """{dotted module name: its file} of every Python module of the package."""
    out = {}
    for path in sorted(SRC.rglob("*.py")):
        parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def resolved(module: str, node: ast.ImportFrom, is_package: bool) -> str:
    """The absolute module an ImportFrom names."""
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(module: str, path: pathlib.Path, top_level_only: bool):
    """(imported module, names) of each import of `module` inside the package."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    for node in nodes:
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "lfdvr" or alias.name.startswith("lfdvr."):
                    yield alias.name, ()
        elif isinstance(node, ast.ImportFrom):
            target = resolved(module, node, path.name == "__init__.py")
            if target == "lfdvr" or target.startswith("lfdvr."):
                yield target, tuple(a.name for a in node.names)


def test_no_module_imports_the_packages_face():
    mods = modules()
    offenders = []
    for module, path in mods.items():
        if module == "lfdvr":
            continue
        for target, names in imports(module, path, top_level_only=False):
            if target != "lfdvr":
                continue
            # `from lfdvr import _core` (a submodule) is an import of that module.
            face = [n for n in names if f"lfdvr.{n}" not in mods and n != "_core"]
            if face or not names:
                offenders.append(f"{module} imports {face or 'lfdvr'} from the package's face")
    assert not offenders, "\n".join(offenders)


def test_the_top_level_imports_hold_no_circle():
    mods = modules()
    graph = {}
    for module, path in mods.items():
        deps = set()
        for target, names in imports(module, path, top_level_only=True):
            for name in names or ("",):
                sub = f"{target}.{name}"
                dep = sub if sub in mods else target
                if dep in mods and dep != module and dep != "lfdvr":
                    deps.add(dep)
        graph[module] = deps
    state, stack, circles = {}, [], []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == "open":
                circles.append(" -> ".join(stack[stack.index(d) :] + [d]))
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not circles, "\n".join(circles)


def test_only_the_command_line_imports_the_command_line():
    """`lfdvr.cli` is the command line's own: the library under it never imports it."""
    mods = modules()
    offenders = []
    for module, path in mods.items():
        if module == "lfdvr.cli" or module.startswith("lfdvr.cli."):
            continue
        for target, names in imports(module, path, top_level_only=False):
            subs = [f"{target}.{n}" for n in names] if names else [target]
            if any(t == "lfdvr.cli" or t.startswith("lfdvr.cli.") for t in [target, *subs]):
                offenders.append(f"{module} imports {target}")
    assert not offenders, "\n".join(offenders)
