"""Execute the jupytext notebooks and keep them as ``.ipynb`` (with outputs) and ``.html``.

``symmotor reproduce`` calls :func:`execute_notebooks` on ``notebooks/``; the executed
copies can then be opened in Jupyter or a browser, and published in the documentation
site (``SYMMOTOR_EXECUTED_NOTEBOOKS=OUT/notebooks mkdocs build``).
"""
from __future__ import annotations

import re
import sys
import time
from pathlib import Path

from symmotor.util.io import write_atomic
from symmotor.util.parallel import thread_map

__all__ = ["execute_notebooks", "print_to_stderr"]

_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
ERROR_LINES = 20
"""Lines of the traceback kept in a failing notebook's ``error``."""


def print_to_stderr(message):
    """Default progress callback: ``message`` on stderr (stdout stays clean for ``--json``).

    Parameters
    ----------
    message : str
        One progress line.
    """
    print(message, file=sys.stderr, flush=True)


def _error_text(exc):
    """The first lines of a notebook failure, without terminal colours."""
    text = str(exc)
    traceback = getattr(exc, "traceback", None)  # nbclient's CellExecutionError
    if traceback:
        text = traceback
    lines = [ln.rstrip() for ln in _ANSI.sub("", text).splitlines()]
    lines = [ln for ln in lines if ln.strip() and set(ln.strip()) != {"-"}]
    ename, evalue = getattr(exc, "ename", None), getattr(exc, "evalue", None)
    start = next((i for i, ln in enumerate(lines) if ename and ln.startswith(ename)), 0)
    head = lines[start:start + ERROR_LINES]  # from IPython's "Name  Traceback" header
    if ename:
        last = f"{ename}: {evalue}"
        if last not in head:
            head.append(last)
    return "\n".join(head) or type(exc).__name__


def execute_notebooks(src_dir, out_dir, timeout=600, progress=print_to_stderr):
    """Convert, execute and export every jupytext notebook ``src_dir/*.py``.

    Each file (jupytext percent format) is read with jupytext, executed with nbclient in
    a ``python3`` kernel whose working directory is ``src_dir``, and written, outputs
    included, as ``out_dir/notebooks/<name>.ipynb`` and (nbconvert's ``HTMLExporter``)
    ``out_dir/notebooks/<name>.html``, both atomically. A notebook that fails is recorded
    with its error and still written up to the failing cell (the error output included);
    the others run regardless. Each notebook has its own kernel process, so up to
    :func:`symmotor.util.parallel.threads` of them run side by side.

    Parameters
    ----------
    src_dir : str or Path
        Folder of the ``*.py`` notebooks, e.g. ``notebooks``; started in name order.
    out_dir : str or Path
        Output folder of the run (``symmotor reproduce --out``); the files go to its
        ``notebooks/`` subfolder, created when missing.
    timeout : float, default 600
        Seconds a single cell may run before the notebook is stopped as failed.
    progress : callable, default print_to_stderr
        Called with one line of text when a notebook starts and ends; ``None`` is silent.

    Returns
    -------
    dict
        ``{name: {"ipynb": str, "html": str, "wall_s": float, "error": str or None}}``
        keyed by the file stem (``"01_arm_dynamics"``): paths of the written files, wall
        time of conversion, execution and export, and ``None`` or the first lines of the
        traceback (ending with ``ExceptionName: message``). JSON-serialisable.

    Raises
    ------
    FileNotFoundError
        ``src_dir`` is not a folder.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> src = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (src / "a.py").write_text("# %%\\nprint(6 * 7)\\n")
    >>> res = execute_notebooks(src, src / "out", progress=None)
    >>> res["a"]["error"] is None
    True
    """
    src_dir = Path(src_dir).resolve()
    if not src_dir.is_dir():
        raise FileNotFoundError(f"no notebook folder {src_dir}")
    dest = Path(out_dir) / "notebooks"
    say = progress or (lambda message: None)
    paths = sorted(src_dir.glob("*.py"))
    number = {path.stem: f"{i}/{len(paths)}" for i, path in enumerate(paths, 1)}

    def run(path):
        say(f"[notebooks] {number[path.stem]} {path.stem}: running")
        res = _execute_one(path, src_dir, dest, timeout)
        status = "ok" if res["error"] is None else "FAILED: " + res["error"].splitlines()[-1]
        say(f"[notebooks] {number[path.stem]} {path.stem}: {status} ({res['wall_s']:.1f} s)")
        return res
    # each notebook runs in its own kernel process: several side by side
    return dict(zip((p.stem for p in paths), thread_map(run, paths)))


def _execute_one(path, src_dir, dest, timeout):
    """Execute one notebook and write its ``.ipynb`` and ``.html`` (see
    :func:`execute_notebooks`); returns its result entry."""
    import jupytext
    import nbclient
    import nbformat
    from nbconvert import HTMLExporter

    name = path.stem
    t0 = time.perf_counter()
    error, nb = None, None
    try:
        nb = jupytext.read(path)
        client = nbclient.NotebookClient(
            nb, timeout=timeout, kernel_name="python3",
            resources={"metadata": {"path": str(src_dir)}})
        client.execute()
    except Exception as exc:  # noqa: BLE001 - recorded; the other notebooks still run
        error = _error_text(exc)
    if nb is None:  # not even readable: an empty notebook carrying the error
        nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell(
            f"`{path.name}` could not be read:\n\n```\n{error}\n```")])
    ipynb, html = dest / f"{name}.ipynb", dest / f"{name}.html"
    write_atomic(ipynb, nbformat.writes(nb))
    try:
        body, _ = HTMLExporter().from_notebook_node(nb)
    except Exception as exc:  # noqa: BLE001 - an export failure is the notebook's error
        error = error or f"HTML export: {_error_text(exc)}"
        body = f"<pre>{name}: HTML export failed</pre>"
    write_atomic(html, body)
    return {"ipynb": str(ipynb), "html": str(html), "wall_s": time.perf_counter() - t0,
            "error": error}
