"""The documentation site and the notebook executor of ``symmotor reproduce``.

- ``mkdocs build --strict`` succeeds (slow: about a minute) and the API pages hold the
  main classes; every module of the documented subpackages has an API entry (fast, so
  that a new or renamed module is noticed without building).
- :func:`symmotor.reproduce.notebooks.execute_notebooks` on two generated notebooks, one
  that runs and one that raises.
"""
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
API = ROOT / "docs" / "api"
SUBPACKAGES = ("model", "networks", "control", "analysis")


@pytest.mark.parametrize("pkg", SUBPACKAGES)
def test_every_module_has_an_api_entry(pkg):
    page = (API / f"{pkg}.md").read_text()
    root = ROOT / "symmotor" / pkg
    # Modules and subpackages by dotted name below the package ("gating",
    # "paradigms", "paradigms.trials").
    modules = sorted(".".join(p.relative_to(root).with_suffix("").parts).removesuffix(
        ".__init__") for p in root.rglob("*.py") if p != root / "__init__.py")
    missing = [m for m in modules if f"::: symmotor.{pkg}.{m}\n" not in page + "\n"]
    stale = [line for line in page.splitlines() if line.startswith("::: ")
             and line[4:].strip().removeprefix(f"symmotor.{pkg}.") not in modules]
    assert not missing, f"docs/api/{pkg}.md lacks ::: entries for {missing}"
    assert not stale, f"docs/api/{pkg}.md documents modules that no longer exist: {stale}"


@pytest.mark.slow
def test_docs_build_strict(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings_handlers.python")
    pytest.importorskip("mkdocs_jupyter")
    mkdocs = shutil.which("mkdocs", path=str(Path(sys.executable).parent)) or shutil.which("mkdocs")
    cmd = [mkdocs] if mkdocs else [sys.executable, "-m", "mkdocs"]
    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    env.pop("SYMMOTOR_EXECUTED_NOTEBOOKS", None)
    proc = subprocess.run([*cmd, "build", "--strict", "--site-dir", str(site)], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-6000:]
    model = (site / "api" / "model" / "index.html").read_text()
    control = (site / "api" / "control" / "index.html").read_text()
    assert 'id="symmotor.model.plant.Plant"' in model
    assert 'id="symmotor.control.state.ControllerState"' in control
    for pkg in (*SUBPACKAGES, "recipes"):
        assert (site / "api" / pkg / "index.html").is_file()
    for nb in sorted((ROOT / "notebooks").glob("*.py")):
        page = site / "notebooks" / nb.stem / "index.html"
        assert page.is_file(), f"notebook page {nb.stem} missing"
    index = (site / "index.html").read_text()
    assert "mkdocs build --strict" in index and "symmotor reproduce" in index
    for page in ("reproduction", "bifurcations", "paradigms", "sweeps", "retention",
                 "performance"):
        assert (site / "results" / page / "index.html").is_file(), page
    # Equations render offline: MathJax is in the site and no page loads a script or a
    # style sheet from the network (the notebook pages import mermaid from a CDN only
    # when they hold a diagram; none does).
    assert (site / "javascripts" / "mathjax" / "MathJax.js").is_file()
    assert (site / "javascripts" / "mathjax" / "config" / "TeX-AMS-MML_HTMLorMML-full.js").is_file()
    remote = re.compile(r"<(?:script|link)[^>]+(?:src|href)=\"(?:https?:)?//[^\"]+\"")
    fetched = {str(p.relative_to(site)): remote.findall(p.read_text())
               for p in site.rglob("*.html")}
    fetched = {k: v for k, v in fetched.items() if v}
    assert not fetched, fetched
    page = (site / "notebooks" / "02_simplified_system" / "index.html").read_text()
    assert "javascripts/mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full" in page


GOOD = """# %% [markdown]
# # A notebook that works

# %%
import os
value = 6 * 7
print("answer", value)

# %%
open("data.txt").read().strip()
"""

BAD = """# %%
x = 1

# %%
def deep():
    raise ValueError("broken on purpose")
deep()

# %%
print("never runs")
"""


def test_execute_notebooks(tmp_path):
    pytest.importorskip("nbclient")
    pytest.importorskip("nbconvert")
    from symmotor.reproduce.notebooks import execute_notebooks
    src = tmp_path / "nbs"
    src.mkdir()
    (src / "good.py").write_text(GOOD)
    (src / "bad.py").write_text(BAD)
    (src / "data.txt").write_text("from the notebook folder\n")  # cwd = src
    lines = []
    res = execute_notebooks(src, tmp_path / "out", timeout=120, progress=lines.append)
    assert sorted(res) == ["bad", "good"]
    json.dumps(res)  # goes into results.json as is
    out = tmp_path / "out" / "notebooks"
    good, bad = res["good"], res["bad"]
    assert good["error"] is None
    assert Path(good["ipynb"]) == out / "good.ipynb" and Path(good["html"]) == out / "good.html"
    assert good["wall_s"] > 0
    nb = json.loads((out / "good.ipynb").read_text())
    texts = ["".join(o.get("text", "")) + json.dumps(o.get("data", {}))
             for c in nb["cells"] if c["cell_type"] == "code" for o in c["outputs"]]
    assert any("answer 42" in t for t in texts)
    assert any("from the notebook folder" in t for t in texts)
    assert "answer 42" in (out / "good.html").read_text()

    assert bad["error"] is not None
    assert "ValueError: broken on purpose" in bad["error"]
    assert "\x1b[" not in bad["error"] and len(bad["error"].splitlines()) <= 21
    assert (out / "bad.ipynb").is_file() and (out / "bad.html").is_file()
    bad_nb = json.loads((out / "bad.ipynb").read_text())
    assert any(o.get("output_type") == "error" for c in bad_nb["cells"]
               if c["cell_type"] == "code" for o in c["outputs"])
    assert not list(out.glob("*.tmp"))  # atomic writes leave no temporaries
    assert any("bad" in ln and "FAILED" in ln for ln in lines)
    assert any("good" in ln and "ok" in ln for ln in lines)


def test_execute_notebooks_missing_folder(tmp_path):
    from symmotor.reproduce.notebooks import execute_notebooks
    with pytest.raises(FileNotFoundError):
        execute_notebooks(tmp_path / "nope", tmp_path / "out", progress=None)
