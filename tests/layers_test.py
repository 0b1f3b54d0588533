"""The package's layers point one way, and the README's own-experiment block is the fourth
notebook and runs as written."""
import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
PKG = ROOT / "symmotor"
#: Each layer may import itself and the layers before it (util is below everything; the
#: compiled kernels sit on util, below the model and the networks that use them).
ORDER = ["util", "kernel", "model", "networks", "control", "analysis", "recipes", "reproduce",
         "cli"]


def _layer(module):
    parts = module.split(".")
    if parts[0] != "symmotor" or len(parts) == 1:
        return None
    return parts[1] if parts[1] in ORDER else ("cli" if parts[1] == "__main__" else None)


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module, node.lineno
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node.lineno


MODULES = sorted(p for p in PKG.rglob("*.py") if p.name != "__init__.py" or p.parent != PKG)


@pytest.mark.parametrize("path", MODULES, ids=[str(p.relative_to(PKG)) for p in MODULES])
def test_imports_point_down_the_layers(path):
    rel = path.relative_to(PKG)
    own = rel.parts[0].removesuffix(".py") if rel.parts[0] != "__main__.py" else "cli"
    own = own if own in ORDER else "cli"
    bad = [(m, line) for m, line in _imports(path)
           if _layer(m) is not None and ORDER.index(_layer(m)) > ORDER.index(own)]
    assert not bad, f"{rel} ({own}) imports a higher layer: {bad}"


def test_no_library_module_imports_the_report_or_cli():
    library = [p for p in MODULES if p.relative_to(PKG).parts[0] in
               ("util", "kernel", "model", "networks", "control", "analysis",
                "recipes.py")]
    assert len(library) > 20
    hits = [(p.name, m) for p in library for m, _ in _imports(p)
            if m.startswith(("symmotor.reproduce", "symmotor.cli"))]
    assert not hits


def _readme_block():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Your own experiment", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def test_readme_block_is_the_fourth_notebook():
    import jupytext
    nb = jupytext.read(ROOT / "notebooks" / "04_your_own_experiment.py")
    first_code = next(c.source for c in nb.cells if c.cell_type == "code")
    assert first_code.strip() == _readme_block().strip()


def test_readme_block_uses_only_top_level_names():
    tree = ast.parse(_readme_block())
    used = {n.attr for n in ast.walk(tree)
            if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
            and n.value.id == "sm"}
    import symmotor
    assert used and used <= set(symmotor.__all__), used - set(symmotor.__all__)
    imports = {a.name for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))
               for a in n.names}
    assert imports <= {"casadi", "symmotor"}, imports


@pytest.mark.slow
def test_readme_block_runs_as_written(tmp_path):
    script = tmp_path / "experiment.py"
    script.write_text(_readme_block())
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "validation RMS [mm]" in r.stdout and "eigenvalues:" in r.stdout
    assert "lambda cycle map: fixed point" in r.stdout
