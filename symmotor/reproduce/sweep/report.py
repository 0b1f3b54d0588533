"""The sweep's report: per variable and grid point the statistics over seeds, the
fraction of seeds meeting criteria, and figures (:func:`write_report`)."""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from fnmatch import fnmatchcase
from pathlib import Path

from symmotor.reproduce.report import PlanError
from symmotor.reproduce.sweep.plan import _one_line
from symmotor.reproduce.sweep.store import STATUSES, load_store
from symmotor.util.io import write_atomic

__all__ = ["Criterion", "parse_criterion", "summarise", "write_report"]

#: Most figures :func:`write_report` draws without ``variables``.
MAX_FIGURES = 12


_OPS = {"==": lambda a, b: a == b, "!=": lambda a, b: a != b, "<=": lambda a, b: a <= b,
        ">=": lambda a, b: a >= b, "<": lambda a, b: a < b, ">": lambda a, b: a > b}


@dataclass(frozen=True)
class Criterion:
    """``variable OP value``: a numeric comparison, or string (in)equality for a string
    leaf.

    Parameters
    ----------
    text : str
        As given.
    variable : str
        Store variable.
    op : str
        One of ``== != <= >= < >``.
    value : str
        Right-hand side.
    """

    text: str
    variable: str
    op: str
    value: str

    def evaluate(self, ds):
        """Boolean array over the store's dimensions (``False`` where the job is not ok or
        the value is missing).

        Parameters
        ----------
        ds : xarray.Dataset
            The sweep's Dataset.
        """
        import numpy as np
        if self.variable not in ds:
            near = [v for v in ds.data_vars if self.variable.split(".")[0] in v][:6]
            raise PlanError(f"--criterion {self.text!r}: no variable {self.variable!r} in "
                            f"the store" + (f"; e.g. {', '.join(near)}" if near else ""),
                            self.text)
        var = ds[self.variable]
        kind = var.attrs.get("kind", "number" if var.dtype.kind == "f" else "string")
        ok = np.asarray(ds["status"].values == "ok")
        if kind == "string":
            if self.op not in ("==", "!="):
                raise PlanError(f"--criterion {self.text!r}: {self.variable} is a string; "
                                "compare it with == or !=", self.text)
            raw = np.asarray(var.values)
            vals = np.array([str(v) for v in raw.ravel()], dtype=object).reshape(raw.shape)
            hit = np.asarray(_OPS[self.op](vals, self.value), dtype=bool)
            return ok & hit & (vals != "")
        rhs = self.value.strip().lower()
        if rhs in ("true", "false"):
            number = 1.0 if rhs == "true" else 0.0
        else:
            try:
                number = float(self.value)
            except ValueError:
                raise PlanError(f"--criterion {self.text!r}: {self.variable} is numeric; "
                                f"{self.value!r} is not a number", self.text) from None
        vals = np.asarray(var.values, dtype=float)
        with np.errstate(invalid="ignore"):
            hit = _OPS[self.op](vals, number)
        return ok & hit & np.isfinite(vals)


def parse_criterion(text):
    """A :class:`Criterion` from ``'task1.rms_mm.total<=4'`` or
    ``'task3_stable.verdict==partitioned and stable'``.

    Parameters
    ----------
    text : str
        ``VARIABLE OP VALUE`` with OP one of ``== != <= >= < >``.

    Examples
    --------
    >>> parse_criterion("task1.rms_mm.total <= 4")
    Criterion(text='task1.rms_mm.total <= 4', variable='task1.rms_mm.total', op='<=', value='4')
    """
    m = re.fullmatch(r"\s*([^=!<>\s][^=!<>]*?)\s*(==|!=|<=|>=|<|>)\s*(.*?)\s*", str(text))
    if not m or not m.group(3):
        raise PlanError(f"--criterion {text!r}: expected VARIABLE OP VALUE with OP one of "
                        "== != <= >= < >", str(text))
    return Criterion(str(text), m.group(1), m.group(2), m.group(3))


def _t975(n):
    from scipy import stats
    return float(stats.t.ppf(0.975, n - 1)) if n >= 2 else float("nan")


def _numeric_vars(ds):
    return [n for n in sorted(ds.data_vars)
            if ds[n].dtype.kind == "f" and n != "wall_s"] + ["wall_s"]


def _points(ds):
    """Grid points as ``(label, {dim: index})``; one point without a grid."""
    import itertools
    dims = [d for d in ds["status"].dims if d != "seed"]
    out = []
    for combo in itertools.product(*(range(ds.sizes[d]) for d in dims)):
        sel = dict(zip(dims, combo))
        label = ", ".join(f"{d}={_coord_text(ds[d].values[i])}" for d, i in sel.items())
        out.append((label or "all", sel))
    return out


def _coord_text(v):
    if isinstance(v, float) or hasattr(v, "dtype") and v.dtype.kind == "f":
        return f"{float(v):g}"
    return str(v)


def _stats(values):
    import numpy as np
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return {"n": 0, "mean": None, "sd": None, "ci95": [None, None]}
    mean = float(v.mean())
    if n < 2:
        return {"n": 1, "mean": mean, "sd": None, "ci95": [None, None]}
    sd = float(v.std(ddof=1))
    half = _t975(n) * sd / math.sqrt(n)
    return {"n": n, "mean": mean, "sd": sd, "ci95": [mean - half, mean + half]}


def summarise(ds, criteria=(), variables=None):
    """Statistics over seeds per grid point of the ok jobs: mean, standard deviation and
    95 % confidence interval (t distribution) per numeric variable, and the fraction of
    seeds meeting each criterion.

    Parameters
    ----------
    ds : xarray.Dataset
        The sweep's Dataset (:func:`load_store`).
    criteria : list of Criterion or str
        Criteria (:func:`parse_criterion`).
    variables : list of str, optional
        Names or glob patterns of the variables to summarise (default: every numeric one).

    Returns
    -------
    dict
        ``jobs`` (counts per status), ``points``, ``stats`` (variable -> point label ->
        ``n, mean, sd, ci95``), ``criteria`` (text -> point label -> ``met, n, fraction``),
        ``failed`` (seed, point, error of each failed job).
    """
    import numpy as np
    crit = [c if isinstance(c, Criterion) else parse_criterion(c) for c in criteria]
    names = _numeric_vars(ds)
    if variables:
        names = [n for n in names if any(fnmatchcase(n, p) for p in variables)]
    status = ds["status"]
    ok = status == "ok"
    points = _points(ds)
    stats = {}
    for name in names:
        var = ds[name].where(ok)
        stats[name] = {label: _stats(var.isel(sel).values) for label, sel in points}
    crit_out = {}
    for c in crit:
        hit = ds["status"].copy(data=c.evaluate(ds))
        crit_out[c.text] = {}
        for label, sel in points:
            n = int(ok.isel(sel).sum())
            met = int(hit.isel(sel).sum())
            crit_out[c.text][label] = {"met": met, "n": n,
                                       "fraction": met / n if n else None}
    failed = []
    for label, sel in points:
        sub = ds.isel(sel)
        for i, seed in enumerate(ds["seed"].values):
            if str(sub["status"].values[i]) == "failed":
                failed.append({"seed": int(seed), "point": label,
                               "error": str(sub["error"].values[i])})
    jobs = {s: int(np.sum(status.values == s)) for s in STATUSES}
    return {"jobs": jobs, "points": [p for p, _ in points], "stats": stats,
            "criteria": crit_out, "failed": failed}


def _fmt(x):
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.4g}" if math.isfinite(x) else str(x)
    return str(x)


def _varies(ds, name):
    import numpy as np
    v = np.asarray(ds[name].where(ds["status"] == "ok").values, dtype=float)
    v = v[np.isfinite(v)]
    return v.size >= 2 and float(v.max() - v.min()) > 1e-12 * max(1.0, abs(float(v.max())))


def _safe(name):
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name)


def _dist_figure(ds, name, points):
    """Strip plot over seeds with a box per grid point."""
    import numpy as np
    from symmotor.util.plotting import plt
    ok = ds["status"] == "ok"
    groups = [np.asarray(ds[name].where(ok).isel(sel).values, dtype=float) for _, sel in points]
    groups = [g[np.isfinite(g)] for g in groups]
    fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(points) + 2), 3.6))
    rng = np.random.default_rng(0)
    nonempty = [i for i, g in enumerate(groups) if g.size]
    if nonempty:
        ax.boxplot([groups[i] for i in nonempty], positions=[i + 1 for i in nonempty],
                   widths=0.5, showfliers=False)
    for i, g in enumerate(groups):
        ax.plot(i + 1 + rng.uniform(-0.12, 0.12, g.size), g, "o", ms=4, alpha=0.7)
    ax.set_xticks(range(1, len(points) + 1))
    ax.set_xticklabels([p for p, _ in points], rotation=20 if len(points) > 3 else 0,
                       fontsize=8, ha="right" if len(points) > 3 else "center")
    ax.set_xlim(0.4, len(points) + 0.6)
    ax.set_ylabel(name, fontsize=8)
    ax.set_title(f"{name}: seeds per grid point (ok jobs)", fontsize=9)
    return fig


def _grid_figure(ds, name, key):
    """Mean over seeds against the grid key ``key`` with the 95 % CI band, one line per
    value combination of the other grid keys."""
    import itertools
    import numpy as np
    from symmotor.util.plotting import plt
    ok = ds["status"] == "ok"
    var = ds[name].where(ok)
    coord = ds[key].values
    numeric = coord.dtype.kind in "fiu"
    x = coord.astype(float) if numeric else np.arange(coord.size)
    others = [d for d in var.dims if d not in ("seed", key)]
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for combo in itertools.product(*(range(ds.sizes[d]) for d in others)):
        sub = var.isel(dict(zip(others, combo)))
        st = [_stats(sub.isel({key: i}).values) for i in range(coord.size)]
        mean = np.array([s["mean"] if s["mean"] is not None else np.nan for s in st])
        lo = np.array([s["ci95"][0] if s["ci95"][0] is not None else np.nan for s in st])
        hi = np.array([s["ci95"][1] if s["ci95"][1] is not None else np.nan for s in st])
        label = ", ".join(f"{d}={_coord_text(ds[d].values[i])}"
                          for d, i in zip(others, combo)) or "mean over seeds"
        line, = ax.plot(x, mean, "o-", label=label)
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    if not numeric:
        ax.set_xticks(x)
        ax.set_xticklabels([str(c) for c in coord], fontsize=8)
    ax.set_xlabel(key)
    ax.set_ylabel(name, fontsize=8)
    ax.set_title(f"{name} against {key}: mean, 95 % CI over seeds", fontsize=9)
    ax.legend(fontsize=7)
    return fig


def write_report(out, criteria=(), variables=None, figures=True):
    """Write ``out/sweep.md`` and ``out/figures/`` from the store ``out/sweep.zarr``;
    returns the summary (:func:`summarise`) with ``report`` and ``figures`` paths.

    Parameters
    ----------
    out : path
        Sweep folder.
    criteria : list of str
        Criteria such as ``"task1.rms_mm.total<=4"`` (:func:`parse_criterion`).
    variables : list of str, optional
        Names or glob patterns (``"task1.rms_mm.*"``) of the variables to tabulate and
        draw; default: every numeric variable in the table, and figures for the criteria's
        variables and up to :data:`MAX_FIGURES` variables that vary.
    figures : bool
        Draw figures.
    """
    out = Path(out)
    store = out / "sweep.zarr"
    if not store.is_dir():
        raise PlanError(f"--report {str(out)!r}: no sweep store {str(store)!r}", str(out))
    crit = [parse_criterion(c) for c in criteria or ()]
    ds = load_store(store)
    summary = summarise(ds, crit, variables)
    plan = json.loads(ds.attrs.get("plan", "{}"))
    points = _points(ds)
    grid_keys = [d for d in ds["status"].dims if d != "seed"]
    drawn = []
    if figures:
        import matplotlib
        matplotlib.use("Agg")
        from symmotor.util.plotting import plt
        chosen = [c.variable for c in crit if ds[c.variable].dtype.kind == "f"]
        pool = [n for n in summary["stats"] if n not in chosen and _varies(ds, n)]
        chosen += pool if variables else pool[:MAX_FIGURES]
        chosen = list(dict.fromkeys(chosen))
        fig_dir = out / "figures"
        fig_dir.mkdir(parents=True, exist_ok=True)
        for name in chosen:
            fig = _dist_figure(ds, name, points)
            path = fig_dir / f"{_safe(name)}.dist.png"
            fig.savefig(path, dpi=100, bbox_inches="tight")
            plt.close(fig)
            drawn.append((name, path.relative_to(out).as_posix(), "distribution over seeds"))
            for key in grid_keys:
                fig = _grid_figure(ds, name, key)
                path = fig_dir / f"{_safe(name)}.vs.{_safe(key)}.png"
                fig.savefig(path, dpi=100, bbox_inches="tight")
                plt.close(fig)
                drawn.append((name, path.relative_to(out).as_posix(), f"against {key}"))
    lines = ["# symmotor sweep report", "",
             f"sections: {', '.join(plan.get('sections', []))}; seeds: "
             f"{len(ds['seed'])} ({_seed_text(ds['seed'].values)}); quick: "
             f"{plan.get('quick')}; symmotor {ds.attrs.get('symmotor_version', '?')}",
             ""]
    if plan.get("options"):
        lines += ["fixed options: " + ", ".join(f"{k}={v}" for k, v in
                                                sorted(plan["options"].items())), ""]
    if grid_keys:
        lines += ["grid: " + "; ".join(f"{k} = {', '.join(_coord_text(v) for v in ds[k].values)}"
                                       for k in grid_keys), ""]
    jobs = summary["jobs"]
    lines += [f"jobs: {jobs['ok']} ok, {jobs['failed']} failed, {jobs['pending']} pending "
              f"(statistics over the ok jobs; store updated {ds.attrs.get('updated', '?')})",
              ""]
    if summary["failed"]:
        lines += ["## Failed jobs", "", "| seed | grid point | error |", "|---|---|---|"]
        lines += [f"| {f['seed']} | {f['point']} | {_md(_one_line(f['error'])[:200])} |"
                  for f in summary["failed"]]
        lines += [""]
    if summary["criteria"]:
        lines += ["## Criteria", "",
                  "Fraction of the ok seeds meeting each criterion (a missing value does "
                  "not meet it).", "", "| criterion | grid point | met / n | fraction |",
                  "|---|---|---|---|"]
        for text, per in summary["criteria"].items():
            lines += [f"| `{_md(text)}` | {p} | {r['met']} / {r['n']} | {_fmt(r['fraction'])} |"
                      for p, r in per.items()]
        lines += [""]
    lines += ["## Statistics over seeds", "",
              "Mean, sample standard deviation and 95 % confidence interval of the mean "
              "(t distribution, n - 1 degrees of freedom).", "",
              "| variable | grid point | n | mean | sd | 95 % CI |", "|---|---|---|---|---|---|"]
    for name, per in summary["stats"].items():
        for p, s in per.items():
            if s["n"] == 0:
                continue
            ci = ("-" if s["ci95"][0] is None else
                  f"[{_fmt(s['ci95'][0])}, {_fmt(s['ci95'][1])}]")
            lines.append(f"| {name} | {p} | {s['n']} | {_fmt(s['mean'])} | {_fmt(s['sd'])} "
                         f"| {ci} |")
    strings = [n for n in sorted(ds.data_vars) if ds[n].attrs.get("kind") == "string"]
    if variables:
        strings = [n for n in strings if any(fnmatchcase(n, p) for p in variables)]
    if strings:
        lines += ["", "## String results", "",
                  "Distinct values over the ok seeds (count).", "",
                  "| variable | grid point | values |", "|---|---|---|"]
        ok = ds["status"] == "ok"
        for n in strings:
            for label, sel in points:
                mask = ok.isel(sel).values
                vals = [str(v) for v in ds[n].isel(sel).values[mask]]
                counts = {v: vals.count(v) for v in dict.fromkeys(vals)}
                if counts:
                    lines.append(f"| {n} | {label} | " + "; ".join(
                        f"{_md(_one_line(v) or '(empty)')[:60]} ({c})"
                        for v, c in counts.items()) + " |")
    if drawn:
        lines += ["", "## Figures", ""]
        lines += [f"![{name}: {what}]({path})\n\n{name}: {what}.\n" for name, path, what in drawn]
    report = out / "sweep.md"
    write_atomic(report, "\n".join(lines) + "\n")
    return {**summary, "report": str(report), "figures": [p for _, p, _ in drawn]}


def _md(text):
    return str(text).replace("|", "\\|")


def _seed_text(seeds):
    seeds = [int(s) for s in seeds]
    if seeds and seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))
