"""Imports run one way: cli/studio -> analysis -> io -> track -> shape -> model."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "kfstudio"
# what each layer may import of kfstudio (besides itself)
ALLOWED = {"model": set(), "shape": {"model"}, "track": {"shape", "model"},
           "io": {"track", "shape", "model"}}


def _imports(path: Path) -> set[str]:
    """The kfstudio subpackages or top-level modules ``path`` imports (relative or not),
    inside functions too."""
    rel = path.relative_to(PACKAGE).parts
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolved against the module's package
                base = list(rel[:-1])[:len(rel) - node.level]
                parts = base + (node.module.split(".") if node.module else [])
                names = parts[:1] or [a.name for a in node.names]
            elif node.module and node.module.split(".")[0] == "kfstudio":
                names = node.module.split(".")[1:2] or [a.name for a in node.names]
            else:
                continue
            out.update(n.removesuffix(".py") for n in names)
        elif isinstance(node, ast.Import):
            out.update(a.name.split(".")[1] for a in node.names
                       if a.name.startswith("kfstudio."))
    return out


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_a_layer_imports_only_the_layers_below_it(layer):
    files = [PACKAGE / "model.py"] if layer == "model" else sorted(
        (PACKAGE / layer).rglob("*.py"))
    bad = {}
    for f in files:
        above = _imports(f) - ALLOWED[layer] - {layer}
        if above:
            bad[str(f.relative_to(PACKAGE))] = sorted(above)
    assert not bad, f"{layer} reaches up into: {bad}"


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    fake = tmp_path / "kfstudio"
    (fake / "track").mkdir(parents=True)
    (fake / "track" / "x.py").write_text("def f():\n    from ..synth.motion import A\n")
    monkeypatch.setattr("tests.test_layers.PACKAGE", fake)
    assert _imports(fake / "track" / "x.py") == {"synth"}
