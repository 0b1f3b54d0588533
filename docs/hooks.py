"""mkdocs hook: publish the notebooks of ``notebooks/`` without copying or symlinking them.

mkdocs only serves files under ``docs_dir``; this hook adds each ``notebooks/*.py``
(jupytext percent format) to the site's files as ``notebooks/<name>.py``, with the
repository root as its source folder, before mkdocs-jupyter sees the file list
(priority 100 runs ahead of the plugins). mkdocs-jupyter then renders them with
``execute: false``. The nav's ``Notebooks: []`` section is filled with every notebook in
name order, so a new notebook needs no edit to ``mkdocs.yml``.

Set ``SYMMOTOR_EXECUTED_NOTEBOOKS=DIR`` (e.g. ``out/notebooks``, written by
``symmotor reproduce``) to publish the executed ``DIR/<name>.ipynb`` instead, outputs
included (they are copied to a temporary folder for the build); a notebook missing there
falls back to its ``.py`` source. The page address is ``notebooks/<name>/`` either way.

MathJax ships with the site: the files of the ``jupyter-server-mathjax`` package (MathJax
2, kept by the Jupyter project) are added as ``javascripts/mathjax/...``, so that a built
site renders its equations without a network.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from importlib.resources import as_file, files as package_files

from mkdocs.plugins import event_priority
from mkdocs.structure.files import File, InclusionLevel

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"

_chosen: list[tuple[str, str]] = []   # (src_uri, src_dir) of each notebook page
_staging: list[str] = []              # temporary folders to remove after the build
MATHJAX = "javascripts/mathjax"       # where the site serves MathJax from


def _choose():
    """Source or executed copy of every notebook, as ``(src_uri, src_dir)``."""
    executed = os.environ.get("SYMMOTOR_EXECUTED_NOTEBOOKS")
    executed = Path(executed).resolve() if executed else None
    chosen, stage = [], None
    for src in sorted(NOTEBOOKS.glob("*.py")):
        ipynb = executed / f"{src.stem}.ipynb" if executed else None
        if ipynb is not None and ipynb.is_file():
            if stage is None:
                stage = tempfile.mkdtemp(prefix="symmotor-docs-")
                _staging.append(stage)
                os.makedirs(os.path.join(stage, "notebooks"))
            shutil.copyfile(ipynb, os.path.join(stage, "notebooks", ipynb.name))
            chosen.append((f"notebooks/{ipynb.name}", stage))
        else:
            chosen.append((f"notebooks/{src.name}", str(ROOT)))
    return chosen


def on_config(config):
    """Pick the notebook files and fill the nav's empty ``Notebooks`` section."""
    _chosen[:] = _choose()
    for entry in config["nav"] or ():
        if isinstance(entry, dict) and entry.get("Notebooks") == []:
            entry["Notebooks"] = [uri for uri, _ in _chosen]
    return config


@event_priority(100)
def on_files(files, config):
    """Add the notebooks to the site's files, ahead of mkdocs-jupyter."""
    for uri, src_dir in _chosen:
        files.append(File(uri, src_dir=src_dir, dest_dir=config["site_dir"],
                          use_directory_urls=config["use_directory_urls"],
                          inclusion=InclusionLevel.INCLUDED))
    with as_file(package_files("jupyter_server_mathjax") / "static") as static:
        stage = tempfile.mkdtemp(prefix="symmotor-mathjax-")
        _staging.append(stage)
        shutil.copytree(static, Path(stage, MATHJAX))
    for path in sorted(Path(stage, MATHJAX).rglob("*")):
        if path.is_file():
            files.append(File(path.relative_to(stage).as_posix(), src_dir=stage,
                              dest_dir=config["site_dir"],
                              use_directory_urls=config["use_directory_urls"]))
    return files


def on_shutdown():
    """Remove the temporary copies of executed notebooks."""
    while _staging:
        shutil.rmtree(_staging.pop(), ignore_errors=True)
