"""Print the package -> package import graph of flowdrive_pipeline and its cycles.

A package is a first-level folder (`metrics`, `cache`, ...); each top-level module (`errors.py`,
`config.py`, ...) counts as its own node. Every import is counted, at module level or inside a
function, so a dependency hidden behind a lazy import still shows. Each edge lists the modules
that make it, so a cycle points at the files to move. With `--inside synth` the nodes are one
package's subpackages and its own modules instead (`synth.map`, `synth.stage`, ...).

    .venv/bin/python scripts/package_graph.py            # edges, then the cycles
    .venv/bin/python scripts/package_graph.py --edges-only
    .venv/bin/python scripts/package_graph.py --inside synth
"""

from __future__ import annotations

import argparse
import ast
from collections import defaultdict
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "flowdrive_pipeline"
ROOT = PACKAGE.name


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def package_of(module: str, top: str = ROOT) -> str:
    """The node of `module` below package `top`: `flowdrive_pipeline.metrics.epdms` -> `metrics`,
    `flowdrive_pipeline` -> `__init__`; below `flowdrive_pipeline.synth`,
    `flowdrive_pipeline.synth.map.roads` -> `map`."""
    rest = module.removeprefix(top).removeprefix(".")
    return rest.split(".")[0] if rest else "__init__"


def is_below(module: str, top: str) -> bool:
    return module == top or module.startswith(top + ".")


def imported_modules(path: Path) -> set[str]:
    """Every flowdrive_pipeline module name `path` imports, anywhere in the file."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.update(f"{node.module}.{alias.name}" for alias in node.names)
            out.add(node.module)
    return {name for name in out if name == ROOT or name.startswith(ROOT + ".")}


def package_edges(inside: str | None = None) -> dict[tuple[str, str], set[str]]:
    """(importer package, imported package) -> the importing modules; self-edges left out. With
    `inside` (`synth`): between that package's subpackages and modules, imports within it only."""
    top = ROOT if inside is None else f"{ROOT}.{inside}"
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    edges: dict[tuple[str, str], set[str]] = defaultdict(set)
    for name, path in modules.items():
        if not is_below(name, top):
            continue
        for target in imported_modules(path):
            # `from a.b import c` names a.b.c even when c is a function: keep the known module
            while target not in modules and "." in target:
                target = target.rsplit(".", 1)[0]
            if not is_below(target, top):
                continue
            src, dst = package_of(name, top), package_of(target, top)
            if src != dst and dst != "__init__":
                edges[(src, dst)].add(name.removeprefix(ROOT + "."))
    return dict(edges)


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one node (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        top = stack.pop()
                        on_stack.discard(top)
                        component.append(top)
                        if top == node:
                            break
                    if len(component) > 1:
                        components.append(sorted(component))
            elif child not in index:
                index[child] = low[child] = len(index)
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(graph.get(child, ())))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return components


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--edges-only", action="store_true", help="no module lists, no cycles")
    parser.add_argument("--inside", metavar="PACKAGE", help="the graph inside one package")
    args = parser.parse_args()
    edges = package_edges(args.inside)
    graph: dict[str, set[str]] = defaultdict(set)
    for src, dst in edges:
        graph[src].add(dst)
        graph.setdefault(dst, set())
    for (src, dst), importers in sorted(edges.items()):
        made_by = "" if args.edges_only else f"  ({', '.join(sorted(importers))})"
        print(f"{src} -> {dst}{made_by}")
    if args.edges_only:
        return
    components = strongly_connected(graph)
    print(f"\n{len(edges)} edges, {len(components)} package cycle(s)")
    for component in components:
        print("cycle: " + " <-> ".join(component))
        for src in component:
            for dst in component:
                if (src, dst) in edges:
                    print(f"  {src} -> {dst}: {', '.join(sorted(edges[(src, dst)]))}")


if __name__ == "__main__":
    main()
