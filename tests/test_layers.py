"""Packages import only downwards in one layer order (docs/architecture.md, "Layers"), counting
imports inside functions and under TYPE_CHECKING too: a lazy import still couples two packages.

A package may import its own modules, the foundation, and packages of lower layers; packages in
one layer above the foundation do not import each other. The foundation's modules may import
each other (tests/test_imports.py keeps that acyclic). Inside `synth` the same rule orders its
subpackages (SYNTH_LAYERS): map below traffic below sensors below output, the stage modules on
top (they may import each other)."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "architecture.md"

# Bottom to top. `__init__` is the package's own (empty) __init__.py.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("__init__", "errors", "parent_death", "_forkserver_init", "atomic", "locking", "manifest",
     "geometry", "workspace", "config", "parallel", "runner", "cli_common", "planners",
     "predictions"),  # fmt: skip
    ("navsim",),
    ("storage",),
    ("pdm",),
    ("metric_cache",),
    ("metrics",),
    ("synth", "curation", "cache"),
    ("anchors", "fields"),
    ("model",),
    ("train",),
    ("predict",),
    ("report",),
    ("experiments",),
    ("cli",),
)
# Inside synth, bottom to top: subpackages, then synth's own modules (the stages).
SYNTH_LAYERS: tuple[tuple[str, ...], ...] = (
    ("__init__",),
    ("map",),
    ("traffic",),
    ("sensors",),
    ("output",),
    ("generate", "stage", "command", "followups", "followups_command"),
)


def package_graph() -> ModuleType:
    script = ROOT / "scripts" / "package_graph.py"
    spec = importlib.util.spec_from_file_location("package_graph", script)
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def layer_of(layers: tuple[tuple[str, ...], ...] = LAYERS) -> dict[str, int]:
    return {package: i for i, layer in enumerate(layers) for package in layer}


def violations(
    edges: dict[tuple[str, str], set[str]],
    layers: tuple[tuple[str, ...], ...] = LAYERS,
    open_layers: frozenset[int] = frozenset({0}),
) -> list[str]:
    """One line per import against the order: `metrics -> cache (metrics.x): layer 5 -> 6`.
    Nodes of one of the `open_layers` may import each other."""
    layer = layer_of(layers)
    out = []
    for (src, dst), importers in sorted(edges.items()):
        upward = layer[dst] > layer[src]
        sideways = layer[dst] == layer[src] and layer[src] not in open_layers
        if upward or sideways:
            out.append(f"{src} -> {dst} ({', '.join(sorted(importers))}): layer {layer[src]} "
                       f"imports layer {layer[dst]}")  # fmt: skip
    return out


def test_every_package_has_a_layer() -> None:
    found = {path.stem if path.is_file() else path.name
             for path in (ROOT / "flowdrive_pipeline").iterdir()
             if (path.suffix == ".py") or (path / "__init__.py").is_file()}  # fmt: skip
    assert found == set(layer_of()), f"not in LAYERS: {found - set(layer_of())}; gone: " \
        f"{set(layer_of()) - found}"


def test_imports_follow_the_layers() -> None:
    edges = package_graph().package_edges()
    assert len(edges) > 100  # the whole package was read
    bad = violations(edges)
    assert not bad, "imports against the layer order:\n" + "\n".join(bad)


def test_a_reverse_import_is_caught() -> None:
    # metric_cache (layer 4) importing metrics (layer 5), and two packages of one layer
    edges = {
        ("metric_cache", "metrics"): {"metric_cache.builder"},
        ("fields", "anchors"): {"f"},
        ("metrics", "metric_cache"): {"metrics.epdms"},
        ("config", "errors"): {"config"},
    }
    assert violations(edges) == [
        "fields -> anchors (f): layer 7 imports layer 7",
        "metric_cache -> metrics (metric_cache.builder): layer 4 imports layer 5",
    ]


SYNTH_OPEN = frozenset({0, len(SYNTH_LAYERS) - 1})


def test_every_synth_subpackage_and_module_has_a_layer() -> None:
    synth = ROOT / "flowdrive_pipeline" / "synth"
    found = {path.stem if path.is_file() else path.name for path in synth.iterdir()
             if (path.suffix == ".py") or (path / "__init__.py").is_file()}  # fmt: skip
    assert found == set(layer_of(SYNTH_LAYERS))


def test_synth_imports_follow_its_layers() -> None:
    edges = package_graph().package_edges(inside="synth")
    assert len(edges) > 10  # the whole of synth was read
    bad = violations(edges, SYNTH_LAYERS, SYNTH_OPEN)
    assert not bad, "imports against synth's layer order:\n" + "\n".join(bad)


def test_a_reverse_import_inside_synth_is_caught() -> None:
    # map (layer 1) importing traffic (2), output importing a stage; stages import each other
    edges = {("map", "traffic"): {"synth.map.roads"}, ("traffic", "map"): {"synth.traffic.fleet"},
             ("stage", "generate"): {"synth.stage"}, ("output", "stage"): {"synth.output.logs"}}
    assert violations(edges, SYNTH_LAYERS, SYNTH_OPEN) == [
        "map -> traffic (synth.map.roads): layer 1 imports layer 2",
        "output -> stage (synth.output.logs): layer 4 imports layer 5",
    ]


def listed_layers(marker: str) -> list[tuple[str, ...]]:
    """The numbered list between `<!-- MARKER:begin` and `<!-- MARKER:end` of the doc."""
    text = DOC.read_text()
    block = text[text.index(f"<!-- {marker}:begin"):text.index(f"<!-- {marker}:end")]
    return [tuple(re.findall(r"`(\w+)`", line)) for line in block.splitlines()
            if re.match(r"\d+\. ", line)]  # fmt: skip


def test_the_architecture_doc_lists_these_layers() -> None:
    assert listed_layers("layers") == list(LAYERS), \
        "docs/architecture.md's layer list differs from LAYERS"
    assert listed_layers("synth-layers") == list(SYNTH_LAYERS), \
        "docs/architecture.md's synth layer list differs from SYNTH_LAYERS"
