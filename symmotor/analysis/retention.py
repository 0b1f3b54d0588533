"""Did a controller keep each behaviour with its own module? The outcome of a two-context run.

After module 1 has learned context 1 and a second module has met context 2, one of five
things has happened (the module ``original`` is the one trained in context 1):

``retained``
    module ``original`` claims context 1 and the other module context 2, each with mean
    responsibility >= ``level``, and each context's error with its winning module alone is
    within ``ratio`` times the same seed's single-module task;
``degraded``
    the same assignment, but an error beyond ``ratio`` times its reference;
``swapped``
    the modules exchanged contexts (a partition, but the wrong one: the module trained in
    context 1 now answers for context 2);
``merged``
    one module wins both contexts;
``blended``
    in some context no module reaches ``level``.

A stability proof (a cycle-map multiplier inside the unit circle) says the regime
persists; it is reported beside the outcome, never in its place.

With more contexts and a pool of modules (:func:`classify_contexts`) no module is tied to a
context in advance: ``retained`` when every context has a module of its own (distinct
winners) with mean responsibility >= ``level`` and error within ``ratio`` times the
context's single-module reference, else ``blended`` (some context without a winner at
``level``), ``shared`` (one module wins several contexts) or ``degraded`` (a module of its
own, but an error beyond ``ratio``). :func:`engaged_modules` counts the spare modules a
run recruited: a spare is *engaged* when its mean responsibility over a set of training
exceeded one half in some set.

:func:`trace` shows how an outcome came about: it trains a controller and records, after
every set, the gating state (lambda, sigma^2, the strategy's own z), how far each module's
inverse and forward weights have moved, and each module's errors alone in each context.

Examples
--------
>>> out = classify_outcome([0.97, 0.03], [0.02, 0.98], errors=(3.3, 3.4),
...                        references=(3.2, 3.0))
>>> out["outcome"], out["winners"], [round(r, 3) for r in out["error_ratio"]]
('retained', [1, 2], [1.031, 1.133])
>>> classify_outcome([0.05, 0.95], [0.96, 0.04])["outcome"]
'swapped'
>>> three = {"null": [0.95, 0.03, 0.02], "curl+40": [0.02, 0.97, 0.01],
...          "curl-40": [0.03, 0.9, 0.07]}
>>> out = classify_contexts(three)
>>> out["outcome"], out["winners"]
('shared', {'null': 1, 'curl+40': 2, 'curl-40': 2})
>>> engaged_modules([[0.9, 0.1, 0.0], [0.3, 0.6, 0.1], [0.2, 0.7, 0.1]])["engaged"]
[2]
"""
from __future__ import annotations

import numpy as np

__all__ = ["OUTCOMES", "CONTEXT_OUTCOMES", "classify_outcome", "classify_contexts",
           "intermediate_expression", "engaged_modules", "trace"]

#: The outcomes, best first.
OUTCOMES = ("retained", "degraded", "swapped", "merged", "blended")

#: The outcomes of :func:`classify_contexts` (a pool of modules, any number of contexts),
#: best first.
CONTEXT_OUTCOMES = ("retained", "degraded", "shared", "blended")


def _check_limits(level, ratio):
    if not 0.5 < level <= 1:
        raise ValueError(f"level must lie in (0.5, 1], got {level!r}")
    if not ratio >= 1:
        raise ValueError(f"ratio must be >= 1, got {ratio!r}")


def classify_outcome(lam_context1, lam_context2, errors=None, references=None, original=0,
                     level=0.9, ratio=1.25):
    """The outcome of a two-context run (module docstring).

    Parameters
    ----------
    lam_context1, lam_context2 : array-like
        Mean responsibilities of the modules in each context (learning frozen, gating on).
    errors : (float, float), optional
        Each context's error with its winning module alone (e.g. RMS [mm]); without them
        a right assignment counts as ``retained``.
    references : (float, float), optional
        The same seed's single-module errors in each context (required with ``errors``).
    original : int
        Index of the module trained in context 1.
    level : float
        Responsibility a winner must reach, in (0.5, 1].
    ratio : float
        Largest allowed ``error / reference``, >= 1.

    Returns
    -------
    dict
        ``outcome`` (one of :data:`OUTCOMES`), ``winners`` (1-based module per context),
        ``responsibility`` (the winners' mean lambda), ``error_ratio`` (or None), and a
        one-line ``reason``.
    """
    lams = [np.asarray(lam_context1, float), np.asarray(lam_context2, float)]
    if lams[0].shape != lams[1].shape or lams[0].ndim != 1 or lams[0].size < 2:
        raise ValueError("lam_context1 and lam_context2 must be vectors of the same length "
                         f">= 2, got shapes {lams[0].shape} and {lams[1].shape}")
    _check_limits(level, ratio)
    if (errors is None) != (references is None):
        raise ValueError("errors and references go together")
    win = [int(np.argmax(v)) for v in lams]
    top = [float(v[w]) for v, w in zip(lams, win)]
    rel = None if errors is None else [float(e) / float(r) for e, r in zip(errors, references)]
    out = {"winners": [w + 1 for w in win], "responsibility": top, "error_ratio": rel}
    if min(top) < level:
        k = int(np.argmin(top))
        return {"outcome": "blended", **out,
                "reason": f"no module reaches lambda {level} in context {k + 1} "
                          f"(largest {top[k]:.3g})"}
    if win[0] == win[1]:
        return {"outcome": "merged", **out,
                "reason": f"module {win[0] + 1} wins both contexts"}
    if win[0] != original:
        return {"outcome": "swapped", **out,
                "reason": f"module {original + 1}, trained in context 1, now wins context 2; "
                          f"module {win[0] + 1} wins context 1"}
    if rel is not None and max(rel) > ratio:
        k = int(np.argmax(rel))
        return {"outcome": "degraded", **out,
                "reason": f"right assignment, but context {k + 1}'s error is {rel[k]:.3g}x its "
                          f"single-module task (limit {ratio}x)"}
    return {"outcome": "retained", **out,
            "reason": f"module {original + 1} keeps context 1 and module {win[1] + 1} takes "
                      f"context 2, each with lambda >= {level}"
                      + ("" if rel is None else f" and error within {ratio}x its "
                                                "single-module task")}


def classify_contexts(lams, errors=None, references=None, level=0.9, ratio=1.25):
    """The outcome of a run over several contexts with a pool of modules (module
    docstring): does every context have a module of its own?

    Parameters
    ----------
    lams : dict or sequence
        Per context (name -> vector, or a sequence of vectors: contexts ``1``, ``2``, ...)
        the mean responsibilities of the modules (learning frozen, gating on); >= 2
        contexts, vectors of one length >= 2.
    errors : dict or sequence, optional
        Each context's error with its winning module alone (e.g. RMS [mm]), keyed or
        ordered as ``lams``; without them distinct winners at ``level`` count as
        ``retained``.
    references : dict or sequence, optional
        Each context's single-module error (required with ``errors``).
    level : float
        Responsibility a winner must reach, in (0.5, 1].
    ratio : float
        Largest allowed ``error / reference``, >= 1.

    Returns
    -------
    dict
        ``outcome`` (one of :data:`CONTEXT_OUTCOMES`), per context ``winners`` (1-based
        module), ``responsibility`` (the winner's mean lambda) and ``error_ratio`` (None
        without errors), and a one-line ``reason``. The checks run in the order blended,
        shared, degraded: the reason names the first that fails.

    Examples
    --------
    >>> lams = {"a": [0.95, 0.05, 0.0], "b": [0.02, 0.96, 0.02], "c": [0.01, 0.04, 0.95]}
    >>> out = classify_contexts(lams, errors={"a": 3.0, "b": 4.0, "c": 5.0},
    ...                         references={"a": 3.0, "b": 4.0, "c": 3.0})
    >>> out["outcome"], out["winners"]
    ('degraded', {'a': 1, 'b': 2, 'c': 3})
    >>> print(out["reason"])
    context c's error is 1.67x its single-module reference (limit 1.25x)
    """
    names = list(lams) if isinstance(lams, dict) else [str(k + 1) for k in range(len(lams))]

    def keyed(values, what):   # per context name, in the order of lams
        if values is None:
            return None
        if isinstance(values, dict):
            ok, out = sorted(values) == sorted(names), values
        else:
            values = list(values)
            ok, out = len(values) == len(names), dict(zip(names, values))
        if not ok:
            raise ValueError(f"{what} must give one value per context {names}, got {values!r}")
        return {k: float(out[k]) for k in names}
    vecs = {k: np.asarray(v, float) for k, v in
            (lams.items() if isinstance(lams, dict) else zip(names, lams))}
    shapes = [v.shape for v in vecs.values()]
    if len(vecs) < 2 or len(set(shapes)) != 1 or len(shapes[0]) != 1 or shapes[0][0] < 2:
        raise ValueError("lams must hold 2 or more contexts, each a vector of the same length "
                         f">= 2, got shapes {[v.shape for v in vecs.values()]}")
    _check_limits(level, ratio)
    if (errors is None) != (references is None):
        raise ValueError("errors and references go together")
    errors, references = keyed(errors, "errors"), keyed(references, "references")
    win = {k: int(np.argmax(v)) for k, v in vecs.items()}
    top = {k: float(vecs[k][w]) for k, w in win.items()}
    rel = None if errors is None else {k: errors[k] / references[k] for k in names}
    out = {"winners": {k: w + 1 for k, w in win.items()}, "responsibility": top,
           "error_ratio": rel}
    low = min(names, key=lambda k: top[k])
    if top[low] < level:
        return {"outcome": "blended", **out,
                "reason": f"no module reaches lambda {level} in context {low} "
                          f"(largest {top[low]:.3g})"}
    for m in sorted(set(win.values())):
        won = [k for k in names if win[k] == m]
        if len(won) > 1:
            return {"outcome": "shared", **out,
                    "reason": f"module {m + 1} wins contexts {', '.join(won)}"}
    if rel is not None:
        worst = max(names, key=lambda k: rel[k])
        if rel[worst] > ratio:
            return {"outcome": "degraded", **out,
                    "reason": f"context {worst}'s error is {rel[worst]:.3g}x its "
                              f"single-module reference (limit {ratio}x)"}
    return {"outcome": "retained", **out,
            "reason": "each context has a module of its own ("
                      + ", ".join(f"{k}: {win[k] + 1}" for k in names)
                      + f") with lambda >= {level}"
                      + ("" if rel is None else f" and error within {ratio}x its "
                                                "single-module reference")}


def intermediate_expression(lam, trained=2, low=0.3, high=0.7, own=0.5):
    """How a field between two known contexts is expressed at the end of its block.

    Parameters
    ----------
    lam : array-like
        Responsibilities (the set-mean lambda at the end of the block), one per module.
    trained : int
        The first ``trained`` modules hold the known contexts; the others are spares.
    low, high : float
        A *blend*: each of the trained modules' lambda within ``[low, high]``.
    own : float
        A *module of its own*: a spare's lambda above ``own``.

    Returns
    -------
    str
        ``"blend"``, ``"own module"`` or ``"one module"`` (neither: it was learned into
        or answered by one module).

    Examples
    --------
    >>> intermediate_expression([0.45, 0.55]), intermediate_expression([0.1, 0.05, 0.85])
    ('blend', 'own module')
    >>> intermediate_expression([0.9, 0.1, 0.0])
    'one module'
    """
    lam = np.asarray(lam, float).ravel()
    if lam.size < trained or trained < 1:
        raise ValueError(f"lam must hold at least trained={trained} entries, got {lam.size}")
    if np.all((lam[:trained] >= low) & (lam[:trained] <= high)):
        return "blend"
    if lam.size > trained and float(lam[trained:].max()) > own:
        return "own module"
    return "one module"


def engaged_modules(lambda_history, first_spare=1, level=0.5):
    """Which spare modules a run recruited: a spare is engaged when its mean
    responsibility over a set of training exceeded ``level`` (one half: it was the
    module mainly expressed) in some set.

    Parameters
    ----------
    lambda_history : array-like
        Mean lambda per set of training, (sets, modules) (``lambda_history`` of
        :func:`~symmotor.control.training.train`, blocks concatenated).
    first_spare : int
        Index of the first spare module (0-based; the modules before it were trained
        before the run).
    level : float
        Set-mean responsibility a spare must exceed, in (0, 1).

    Returns
    -------
    dict
        ``engaged`` (1-based numbers of the engaged spares), ``count`` (how many) and
        ``peak_lambda`` (every module's largest set-mean lambda, spares or not).

    Examples
    --------
    >>> engaged_modules([[0.9, 0.1, 0.0, 0.0], [0.4, 0.55, 0.05, 0.0]])
    {'engaged': [2], 'count': 1, 'peak_lambda': [0.9, 0.55, 0.05, 0.0]}
    """
    h = np.asarray(lambda_history, float)
    if h.ndim != 2 or h.shape[0] < 1 or h.shape[1] < 1:
        raise ValueError(f"lambda_history must be (sets, modules) with at least one set, "
                         f"got shape {h.shape}")
    if not 0 < level < 1:
        raise ValueError(f"level must lie in (0, 1), got {level!r}")
    if int(first_spare) != first_spare or not 0 <= first_spare <= h.shape[1]:
        raise ValueError(f"first_spare must be a module index in [0, {h.shape[1]}], got "
                         f"{first_spare!r}")
    peak = h.max(axis=0)
    engaged = [i + 1 for i in range(int(first_spare), h.shape[1]) if peak[i] > level]
    return {"engaged": engaged, "count": len(engaged),
            "peak_lambda": [float(p) for p in peak]}


def _change(now, start):
    """``||now - start|| / ||start||`` (the absolute change where ``start`` is zero)."""
    d, ref = float(np.linalg.norm(now - start)), float(np.linalg.norm(start))
    return d / ref if ref > 0 else d


def trace(ctrl, protocol, contexts, every=1, progress=None):
    """Train ``ctrl`` on ``protocol`` and record, after every ``every`` sets, what decides
    retention.

    Parameters
    ----------
    ctrl : Controller
        Trained in place (no checkpoint: every set is run).
    protocol : Protocol or Block
        The schedule (:func:`symmotor.control.training.train`).
    contexts : dict
        Context name -> ``{"field": {...}, "cue": float}`` (``cue`` optional), e.g.
        ``{"context1": {"field": {"b_c": 0.0}}, "context2": {"field": {"b_c": 40.0},
        "cue": 1.0}}``.
    every : int
        Record after every ``every``-th set of each block (>= 1).
    progress : callable, optional
        As in :func:`~symmotor.control.training.train`.

    Returns
    -------
    dict
        ``history`` (what ``train`` returns) and ``trace``: per record ``set`` (1-based,
        counted over the whole protocol), ``block``, the state after the set ``lam``,
        ``sig2``, ``z``, ``weight_change`` (per module ``[inverse, forward]``:
        ``||W - W_0|| / ||W_0||`` from the start of the run, the absolute change for a
        module that started at zero), and per context name a dict of per-module lists
        ``rms_mm`` (the module alone, learning frozen: tracking error) and ``fd_rms``
        (its forward model's RMS acceleration error [m/s^2], x and y combined).
    """
    from symmotor.control.training import train, validate
    every = int(every)
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    bad = [k for k, c in contexts.items() if not isinstance(c, dict) or "field" not in c]
    if not contexts or bad:
        raise ValueError("contexts must map names to {'field': {...}, 'cue': ...}; "
                         f"got {contexts!r}")
    start = ctrl.state
    rows, count = [], [0]

    def record(ctrl, block, k):
        count[0] += 1
        if (k + 1) % every:
            return
        now = ctrl.state
        row = {"set": count[0], "block": block.name, "lam": now.lam.tolist(),
               "sig2": now.sig2.tolist(), "z": np.asarray(now.z).tolist(),
               "weight_change": [[_change(w, w0), _change(v, v0)] for w, w0, v, v0 in
                                 zip(now.W, start.W, now.V, start.V)]}
        for name, c in contexts.items():
            vals = [validate(ctrl, field=c["field"], only=i, cue=c.get("cue", 0.0))
                    for i in range(ctrl.n)]
            row[name] = {"rms_mm": [v["rms_mm"]["total"] for v in vals],
                         "fd_rms": [float(np.hypot(v["fd_rms_acc"]["x"],
                                                   v["fd_rms_acc"]["y"])) for v in vals]}
        rows.append(row)

    hist = train(ctrl, protocol, progress=progress, on_set=record)
    return {"history": hist, "trace": rows}
