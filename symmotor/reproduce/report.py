"""Sections of ``symmotor reproduce``: a registry, a run context, and the report writer.

A section is one function registered with :func:`section`; it receives a
:class:`Context`, records table rows and figures through it, and returns a
JSON-serialisable dict that becomes ``results[name]``.

``--set KEY=VALUE`` options are declared: :data:`OPTIONS` maps each key (or a pattern
``prefix.*``) to a validator, a section lists the keys it accepts (``section(...,
options=("strategy", "gating.*"))``), and :func:`check_plan` rejects, before anything
runs, a section name that is not registered, a key that no selected section accepts and
a value its validator refuses.

Output folder ``OUT``: every finished section is merged at once into ``OUT/results.json``
(one key per section) and ``OUT/report_parts.json`` (its title, rows, notes and figures),
and ``OUT/report.md`` is rendered from the merged parts; the three files are replaced
atomically under the lock ``OUT/.results.lock``. So ``--only X`` keeps the other sections'
results, runs sharing a folder do not lose each other's sections, and an interrupted or
failing run keeps what finished. A section that raises is recorded as ``{"error": message,
"type": exception class}``; the remaining sections still run and :func:`run_sections`
raises :class:`SectionFailed` at the end.

``jobs=N`` runs up to N sections at once, each in its own forked process (the sections
share nothing in memory, only files): a section that needs another's product (the
controller's kinematic nets, a task's checkpoint) trains it under a file lock or waits
for the process that holds the lock and then loads it, so every section computes exactly
what it computes alone. A worker dies with its parent (Linux), so a killed run leaves no
section running behind it.
"""
from __future__ import annotations

import contextlib
import json
import math
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from symmotor.util.events import event, scope
from symmotor.util.io import file_lock, json_default, write_atomic

__all__ = ["section", "SECTIONS", "Section", "OPTIONS", "option", "PlanError",
           "SectionFailed", "SectionInterrupted", "Context", "check_plan", "run_sections",
           "render_report"]

SECTIONS: dict = {}

#: ``--set`` keys (or patterns ``prefix.*``) -> validator ``f(key, value)`` raising
#: ``ValueError`` for a value it refuses.
OPTIONS: dict = {}


@dataclass(frozen=True)
class Section:
    """A registered section: name, function, report title, run order, ``--set`` keys, and
    the sections whose products it reuses (``after``)."""

    name: str
    func: object
    title: str
    order: int
    options: tuple = ()
    after: tuple = ()


class PlanError(ValueError):
    """An invalid run plan (section name, ``--set`` key or value); the one-line message
    names the offending ``token``.

    Parameters
    ----------
    message : str
        One line.
    token : str
        The offending section name or ``--set`` item.
    """

    def __init__(self, message, token=""):
        super().__init__(message)
        self.token = token


class SectionFailed(RuntimeError):
    """Raised by :func:`run_sections` after the run when sections failed; the merged
    results, with the error records, are already written.

    Parameters
    ----------
    results : dict
        Merged results (``OUT/results.json``).
    text : str
        Their JSON text.
    failures : dict
        Section name -> ``(record, traceback text)``, the record being ``{"error":
        message, "type": exception class name}``.
    """

    def __init__(self, results, text, failures):
        self.results, self.text, self.failures = results, text, failures
        parts = [f"{n} ({rec['type']}: {_one_line(rec['error'])})"
                 for n, (rec, _) in failures.items()]
        super().__init__(f"{len(parts)} section(s) failed: " + "; ".join(parts))


class SectionInterrupted(KeyboardInterrupt):
    """``KeyboardInterrupt`` during a section, naming it.

    Parameters
    ----------
    section : str
        The interrupted section.
    """

    def __init__(self, section):
        super().__init__(section)
        self.section = section


def _one_line(text):
    return " ".join(str(text).split())


def option(key, validator):
    """Register the ``--set`` key ``key`` (or every key ``prefix.X`` for ``prefix.*``).

    Parameters
    ----------
    key : str
        Key or pattern ending in ``.*``.
    validator : callable
        ``validator(key, value)`` raises ``ValueError`` (message without the key) when
        ``value`` (a string) is refused.
    """
    OPTIONS[key] = validator


def _matches(pattern, key):
    if pattern.endswith(".*"):
        return key.startswith(pattern[:-1]) and len(key) > len(pattern) - 1
    return key == pattern


def _check_strategy(key, value):
    from symmotor.control import gating
    if value not in gating.STRATEGIES:
        raise ValueError(f"not a gating strategy; known: {', '.join(sorted(gating.STRATEGIES))}")


def _check_gating(key, value):
    from dataclasses import fields, replace
    from symmotor.control.gating import GatingParams
    name = key.split(".", 1)[1]
    known = [f.name for f in fields(GatingParams)]
    if name not in known:
        raise ValueError(f"GatingParams has no field {name!r}; known: {', '.join(known)}")
    try:
        number = float(value)
    except ValueError:
        raise ValueError(f"{name} must be a number") from None
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite")
    replace(GatingParams(), **{name: number})  # the dataclass's own checks


def _check_id_velocity(key, value):
    from symmotor.control.controller import ID_VELOCITY
    if value not in ID_VELOCITY:
        raise ValueError(f"the inverse nets' velocity input is one of "
                         f"{', '.join(ID_VELOCITY)} (ControllerParams.id_velocity)")


def _check_switch(key, value):
    if value not in ("on", "off"):
        raise ValueError("must be on or off")


option("strategy", _check_strategy)
option("gating.*", _check_gating)
option("cycle_proof", _check_switch)
option("trace", _check_switch)
option("id_velocity", _check_id_velocity)


def section(name, title=None, order=100, options=(), after=()):
    """Register ``func(ctx) -> dict`` as the reproduce section ``name``.

    Parameters
    ----------
    name : str
        Section name (``--only``).
    title : str, optional
        Report heading (default ``name``).
    order : int
        Run order (then name).
    options : tuple of str
        ``--set`` keys the section accepts, each registered in :data:`OPTIONS` (patterns
        such as ``"gating.*"`` allowed). Default: none.
    after : tuple of str
        Sections that train what this one reuses (the controller's kinematic nets, task
        checkpoints). With ``jobs > 1`` it starts once those of them in the same run have
        finished, so that it does not wait for their locks; it does not make them run,
        and a section that runs alone trains what it needs itself.
    """
    options, after = tuple(options), tuple(after)
    missing = [k for k in options if k not in OPTIONS]
    if missing:
        raise ValueError(f"section {name!r} declares option(s) {missing} that have no "
                         f"validator; register them with option(); known: {sorted(OPTIONS)}")

    def deco(func):
        if name in SECTIONS:
            raise ValueError(f"section {name!r} registered twice")
        SECTIONS[name] = Section(name, func, title or name, order, options, after)
        return func
    return deco


def check_plan(names, options, registry=None):
    """Validate a run plan before anything runs; returns the names in run order.

    Parameters
    ----------
    names : list of str
        Section names (duplicates are dropped).
    options : dict
        ``--set`` options, key -> value (str).
    registry : dict, optional
        Section name -> :class:`Section` (default :data:`SECTIONS`).

    Raises
    ------
    PlanError
        Naming the unknown section, the key no selected section accepts (with the keys
        accepted) or the refused ``key=value``.
    """
    registry = SECTIONS if registry is None else registry
    names = list(dict.fromkeys(names))
    if not names:
        raise PlanError("no section selected", "")
    unknown = [n for n in names if n not in registry]
    if unknown:
        raise PlanError(f"no section named {', '.join(map(repr, unknown))}; known: "
                        f"{', '.join(sorted(registry))}", unknown[0])
    order = sorted(names, key=lambda n: (registry[n].order, n))
    accepted = list(dict.fromkeys(p for n in order for p in registry[n].options))
    for key, value in options.items():
        if not any(_matches(p, key) for p in accepted):
            raise PlanError(f"--set key {key!r} is accepted by none of the selected sections "
                            f"({', '.join(order)}); keys accepted: "
                            f"{', '.join(accepted) or 'none'}", key)
        pattern = next(p for p in accepted if _matches(p, key))
        try:
            OPTIONS[pattern](key, value)
        except Exception as exc:  # noqa: BLE001  (any refusal is a plan error)
            raise PlanError(f"--set key {key!r} refuses value {value!r}: "
                            f"{_one_line(exc) or type(exc).__name__}", key) from None
    return order


@dataclass
class Context:
    """What a section sees: output folder, quick flag, seed, logging, table, figures."""

    out: Path
    quick: bool = False
    seed: int = 0
    options: dict = field(default_factory=dict)
    results: dict = field(default_factory=dict)
    rows: list = field(default_factory=list)
    figures: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    current: str = ""
    jobs: int = 1

    def log(self, *msg):
        """Progress and logs go to stderr, never stdout."""
        print(f"[{self.current}]", *msg, file=sys.stderr, flush=True)

    def row(self, quantity, thesis, this_run):
        """One line of the report table: quantity | thesis | this run."""
        self.rows.append((self.current, quantity, thesis, this_run))

    def note(self, text):
        """A paragraph under the section's heading in the report."""
        self.notes.append((self.current, text))

    def savefig(self, fig, name, caption=""):
        """Save a matplotlib figure as ``out/figures/name.png`` and list it in the report."""
        import matplotlib.pyplot as plt
        path = self.out / "figures" / f"{name}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        self.figures.append((self.current, path.relative_to(self.out).as_posix(), caption))
        event(f"figure {name} written")
        return path

    def progress(self, iterable, total=None, label=""):
        """Yield from ``iterable``, printing a progress line to stderr every ~2 s; each
        item done is an event ``LABEL I/TOTAL`` (:mod:`symmotor.util.events`)."""
        total = total if total is not None else len(iterable)
        t0 = last = time.time()
        for i, item in enumerate(iterable):
            yield item
            event(f"{label} {i + 1}/{total}")
            now = time.time()
            if now - last > 2 or i + 1 == total:
                last = now
                eta = (now - t0) / (i + 1) * (total - i - 1)
                self.log(f"{label} {i + 1}/{total} ({now - t0:.0f} s, eta {eta:.0f} s)")

    def _part(self, name, title, options, error=None):
        """The report part of section ``name``: what it recorded through this context."""
        part = {"title": title, "quick": self.quick, "seed": self.seed, "options": options,
                "rows": [list(r[1:]) for r in self.rows if r[0] == name],
                "notes": [t for s, t in self.notes if s == name],
                "figures": [list(f[1:]) for f in self.figures if f[0] == name]}
        if error is not None:
            part["traceback"] = error
        return part


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else str(v)
    return str(v)


@contextlib.contextmanager
def _sigint_seen():
    """Yield a list that becomes non-empty on Ctrl-C (which still raises
    ``KeyboardInterrupt``): CasADi turns a ``KeyboardInterrupt`` inside a Function call
    into a ``RuntimeError``, and this tells the two apart."""
    seen = []
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield seen
        return

    def handler(signum, frame):
        seen.append(signum)
        signal.default_int_handler(signum, frame)
    signal.signal(signal.SIGINT, handler)
    try:
        yield seen
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _run_order(names, registry):
    return sorted(names, key=lambda n: (registry[n].order if n in registry else math.inf, n))


def render_report(parts, registry=None):
    """Markdown report: the thesis-versus-this-run table, then notes and figures per section.

    Parameters
    ----------
    parts : dict
        Section name -> report part (``OUT/report_parts.json``: ``title``, ``quick``,
        ``seed``, ``options``, ``rows``, ``notes``, ``figures``, ``wall_s`` and
        ``cpu_s`` (the section's wall and CPU time, tabled at the end), ``jobs`` (the
        sections run at once), and ``traceback`` for a failed section).
    registry : dict, optional
        Section name -> :class:`Section`, for the order (default :data:`SECTIONS`).
    """
    registry = SECTIONS if registry is None else registry
    order = _run_order(parts, registry)
    modes = {(parts[n].get("quick"), parts[n].get("seed")) for n in order}
    lines = ["# symmotor reproduction report", ""]
    if len(modes) <= 1:
        quick, seed = next(iter(modes), (None, None))
        lines += [f"quick mode: {quick}; seed: {seed}", ""]
    else:
        lines += ["quick mode and seed differ between sections (see each heading)", ""]
    lines += ["| section | quantity | thesis | this run |", "|---|---|---|---|"]
    lines += [f"| {n} | {q} | {_fmt(t)} | {_fmt(r)} |" for n in order
              for q, t, r in parts[n]["rows"]]
    for name in order:
        part = parts[name]
        lines += ["", f"## {part['title']}", ""]
        if len(modes) > 1:
            lines += [f"_quick mode: {part.get('quick')}; seed: {part.get('seed')}_\n"]
        if part.get("options"):
            lines += ["_options: " + ", ".join(f"{k}={v}" for k, v in
                                               sorted(part["options"].items())) + "_\n"]
        if "traceback" in part:
            last = part["traceback"].strip().splitlines()[-1:] or ["?"]
            lines += [f"**This section failed**: `{last[0]}` (traceback in "
                      "report_parts.json).\n"]
        lines += [text + "\n" for text in part["notes"]]
        lines += [f"![{cap or path}]({path})\n\n{cap}\n" for path, cap in part["figures"]]
    walls = [(n, parts[n]["wall_s"], parts[n].get("cpu_s", math.nan)) for n in order
             if "wall_s" in parts[n]]
    if walls:
        lines += ["", "## Wall time per section", "",
                  "CPU time counts every thread of the run and the processes it waited "
                  "for (notebook kernels); CPU / wall is the number of cores kept busy.",
                  "", "| section | wall time [s] | CPU time [s] | CPU / wall |",
                  "|---|---|---|---|"]
        rows = walls + [("all of the above", sum(w for _, w, _ in walls),
                         sum(c for _, _, c in walls))]
        lines += [f"| {n} | {w:.1f} | {c:.1f} | {c / w if w > 0 else math.nan:.2f} |"
                  for n, w, c in rows]
        jobs = max(parts[n].get("jobs", 1) for n in order)
        if jobs > 1:
            lines += ["", f"Sections ran up to {jobs} at a time (each in its own "
                      "process), so their wall times overlap: the sum is more than the "
                      "run's elapsed time."]
    return "\n".join(lines) + "\n"


def _load(path):
    """The JSON object in ``path``; ``{}`` when missing. An unreadable file is moved aside
    (never overwritten) with a message."""
    try:
        data = json.loads(path.read_text())
        if isinstance(data, dict):
            return data
    except FileNotFoundError:
        return {}
    except (OSError, ValueError):
        pass
    aside = path.with_name(f"{path.name}.unreadable-{time.strftime('%Y%m%d-%H%M%S')}")
    path.replace(aside)
    print(f"symmotor: {path} is not a JSON object; moved to {aside.name}", file=sys.stderr)
    return {}


def _merge(out, name, result, part, registry):
    """Merge one section into ``out``'s results.json, report_parts.json and report.md,
    atomically under the folder's lock; returns the merged results and their text."""
    with file_lock(out / ".results.lock"):
        results, parts = _load(out / "results.json"), _load(out / "report_parts.json")
        results[name], parts[name] = result, part
        results = {n: results[n] for n in _run_order(results, registry)}
        parts = {n: parts[n] for n in _run_order(parts, registry)}
        text = json.dumps(results, indent=2, default=json_default)
        write_atomic(out / "results.json", text)
        write_atomic(out / "report_parts.json",
                     json.dumps(parts, indent=2, default=json_default))
        write_atomic(out / "report.md", render_report(parts, registry))
    return results, text


def run_sections(names, out, quick=False, seed=0, options=None, registry=None, jobs=1):
    """Run the named sections in registry order, merging each into ``out`` as it finishes.

    Parameters
    ----------
    names : list of str
        Sections to run.
    out : path
        Output folder.
    quick : bool
        Shrink long experiments.
    seed : int
        Random seed.
    options : dict, optional
        Section options (``--set KEY=VALUE``), e.g. ``{"strategy": "bayes"}``.
    registry : dict, optional
        Section name -> :class:`Section` (default :data:`SECTIONS`).
    jobs : int, default 1
        Sections run at once, each in its own process (module docstring); as a slot
        frees up, the first section in registry order whose ``after`` sections (see
        :func:`section`) have finished starts.

    Returns
    -------
    results : dict
        The merged ``out/results.json`` (every section run in ``out`` so far).
    text : str
        Its JSON text.

    Raises
    ------
    PlanError
        Before anything runs, for an unknown section or option (see :func:`check_plan`).
    SectionFailed
        After the run, when sections failed (their error records are written).
    SectionInterrupted
        On ``KeyboardInterrupt``; the sections finished before it are written.
    """
    registry = SECTIONS if registry is None else registry
    options = dict(options or {})
    order = check_plan(names, options, registry)
    if int(jobs) != jobs or jobs < 1:
        raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise PlanError(f"output folder {str(out)!r} is an existing file", str(out))
    out.mkdir(parents=True, exist_ok=True)
    ctx = Context(out=out, quick=quick, seed=seed, options=options, jobs=int(jobs))
    results, text, failures = {}, "{}", {}
    if jobs > 1 and len(order) > 1:
        failures = _run_parallel(ctx, order, options, registry, int(jobs))
        with file_lock(out / ".results.lock"):
            results = _load(out / "results.json")
        text = json.dumps(results, indent=2, default=json_default)
    else:
        with _sigint_seen() as interrupted:
            for name in order:
                results, text = _run_one(ctx, registry[name], options, registry,
                                         interrupted, failures)
    if failures:
        raise SectionFailed(results, text, failures)
    return results, text


def _die_with_parent():
    """Ask Linux to SIGKILL this process when its parent dies (no-op elsewhere)."""
    with contextlib.suppress(OSError, AttributeError, TypeError):
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def _worker(ctx, sec, options, registry, conn, parent):
    """One section in a forked process; sends ``(status, failure)`` back on ``conn``."""
    _die_with_parent()
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)
    failures = {}
    try:
        with _sigint_seen() as interrupted:
            _run_one(ctx, sec, options, registry, interrupted, failures)
        conn.send(("done", failures.get(sec.name)))
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # one report, however many Ctrl-Cs
        conn.send(("interrupted", None))
    finally:
        conn.close()


def _run_parallel(ctx, order, options, registry, jobs):
    """Run ``order`` in up to ``jobs`` forked worker processes (see :func:`run_sections`);
    returns the failures."""
    mp = multiprocessing.get_context("fork")
    pending, running, failures = list(order), {}, {}

    def startable():  # the first pending section none of whose `after` is to finish
        waiting = set(pending) | set(running)
        return next((n for n in pending if not waiting & set(registry[n].after)), None)
    try:
        while pending or running:
            while pending and len(running) < jobs and (startable() or not running):
                name = startable() or pending[0]
                pending.remove(name)
                recv, send = mp.Pipe(duplex=False)
                proc = mp.Process(target=_worker, name=f"symmotor-{name}", daemon=False,
                                  args=(ctx, registry[name], options, registry, send,
                                        os.getpid()))
                proc.start()
                send.close()
                running[name] = (proc, recv)
            ended = multiprocessing.connection.wait(
                [proc.sentinel for proc, _ in running.values()])
            for name, (proc, recv) in list(running.items()):
                if proc.sentinel not in ended:
                    continue
                proc.join()
                message = _message(recv)
                del running[name]
                if message is None:
                    _record_death(ctx, registry[name], proc.exitcode, failures, registry)
                elif message[0] == "interrupted":
                    raise KeyboardInterrupt
                elif message[1] is not None:
                    failures[name] = message[1]
    except KeyboardInterrupt:
        # A terminal's Ctrl-C reaches the workers too; a signal to this process alone is
        # passed on to those still running after a moment.
        for proc, _ in running.values():
            proc.join(0.5)
            if proc.exitcode is None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(proc.pid, signal.SIGINT)
        stopped = []
        for name, (proc, recv) in running.items():
            proc.join(60.0)
            if proc.exitcode is None:
                proc.kill()
                proc.join()
            message = _message(recv)
            if message is not None and message[0] == "done":  # it finished meanwhile
                if message[1] is not None:
                    failures[name] = message[1]
            else:
                stopped.append(name)
        raise SectionInterrupted(", ".join(stopped or running) or "?") from None
    return failures


def _message(recv):
    """The worker's report on ``recv``, or None if it died without one."""
    try:
        return recv.recv() if recv.poll() else None
    except EOFError:
        return None
    finally:
        recv.close()


def _record_death(ctx, sec, exitcode, failures, registry):
    """Record a section whose worker process died without reporting (killed, crashed)."""
    how = f"signal {-exitcode}" if exitcode is not None and exitcode < 0 else \
        f"exit code {exitcode}"
    res = {"error": f"the worker process running the section died ({how})",
           "type": "WorkerDied"}
    failures[sec.name] = (res, f"WorkerDied: {res['error']}")
    ctx.current = sec.name
    ctx.log(res["error"])
    part = ctx._part(sec.name, sec.title, {}, failures[sec.name][1])
    _merge(ctx.out, sec.name, res, part, registry)


def _cpu_time():
    """CPU seconds of this process (all threads) and of the children it has waited for."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _run_one(ctx, sec, options, registry, interrupted, failures):
    """Run section ``sec`` and merge its result (or error record) into ``ctx.out``; its
    events (:mod:`symmotor.util.events`) are named ``SECTION: ...``, from ``start`` to
    ``result written``."""
    with scope(sec.name):
        merged = _run_scoped(ctx, sec, options, registry, interrupted, failures)
        event("result written")
    return merged


def _run_scoped(ctx, sec, options, registry, interrupted, failures):
    name = sec.name
    own = {k: v for k, v in options.items() if any(_matches(p, k) for p in sec.options)}
    ctx.current, t0, c0, tb = name, time.time(), _cpu_time(), None
    ctx.log("start")
    try:
        event("start")
        res = sec.func(ctx)
        if not isinstance(res, dict):
            raise TypeError(f"section returned {type(res).__name__}, not a dict")
        res.setdefault("wall_s", time.time() - t0)
        res = json.loads(json.dumps(res, default=json_default))
        ctx.log(f"done in {time.time() - t0:.1f} s")
    except KeyboardInterrupt:
        raise SectionInterrupted(name) from None
    except Exception as exc:  # noqa: BLE001  (recorded, the other sections still run)
        if interrupted:  # Ctrl-C wrapped by CasADi
            raise SectionInterrupted(name) from None
        res = {"error": str(exc) or repr(exc), "type": type(exc).__name__}
        tb = traceback.format_exc()
        failures[name] = (res, tb)
        ctx.log(f"failed after {time.time() - t0:.1f} s: {type(exc).__name__}: "
                f"{_one_line(exc)}")
    ctx.results[name] = res
    part = ctx._part(name, sec.title, own, tb)
    part["wall_s"], part["cpu_s"] = time.time() - t0, _cpu_time() - c0
    part["jobs"] = ctx.jobs
    return _merge(ctx.out, name, res, part, registry)
