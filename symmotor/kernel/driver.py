"""The C driver of the in-place kernel: the loop over steps around a step's cut.

:func:`driver_source` writes ``<name>_run`` and ``<name>_run_batch`` for a
:class:`~symmotor.kernel.rewrite.StepCut`. Per step, ``<name>_run`` calls ``pre_a`` and
the deferred updates' passes (fast mode with deferred updates), then ``pre``, applies
each weight's rank-one update ``W += rate * (c g^T)`` in place (skipped when ``c = 0``,
counted in ``applied``), calls ``post`` and copies the small state into place. The
deferred updates of the last step are applied after the loop.

Guarantees
----------
- Reference mode: the update is the step's own elementwise arithmetic,
  ``W[r + i m] += rate * (c_r * g_i)``, so that with the reference helpers and flags the
  kernel is bit-identical to the interpreted step.
- Fast mode: 2-row updates run through ``symmotor_rank1_2`` on ``(rate c) g^T`` and the
  deferred ones inside the next step's product pass (``fast_passes.c``,
  ``fast_kron_passes.c.in``); the products are formed another way and rounding differs.
  Each pass is one C function called for every weight, so identical modules stay
  identical.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__: list[str] = []  # driver_source is called by symmotor.kernel.inplace only


@dataclass(frozen=True)
class _Layout:
    """Where the driver keeps things: offsets in its scratch buffer ``tmp`` (keys
    ``(part, output index)``, parts ``rate``, ``c``, ``g``, ``s`` (small state), ``y``
    and ``rc`` (deferred product and pending ``rate c``), ``(ga|gb, activation)``
    (this and the last step's activation), ``(h, j)`` (``pre_a``'s shared nodes)), its
    size ``n_tmp``, each record's offset in a step's row of ``rec`` and that row's size
    ``n_rec``."""

    tmp: dict
    n_tmp: int
    rec_off: dict
    n_rec: int


def _layout(step, cut, state, records):
    out_state = {k for _, k in state}
    off, tmp = 0, {}
    for i, k in cut.weights:
        m, n = step.size1_out(k), step.size2_out(k)
        tmp[("rate", k)], tmp[("c", k)] = off, off + 1
        off += 1 + m
        if k in cut.g_alias:
            tmp[("g", k)] = tmp[("g", cut.g_alias[k])]
        else:
            tmp[("g", k)] = off
            off += n
    for k in cut.small + [k for k in cut.post_out if k in out_state]:
        tmp[("s", k)] = off
        off += step.nnz_out(k)
    for k in cut.deferred:  # the product W g and the pending (rate c)
        tmp[("y", k)], tmp[("rc", k)] = off, off + 2
        off += 4
    for q, parts in enumerate(cut.act_parts):  # this step's and the last step's activation
        size = sum(e.numel() for e in parts)
        tmp[("ga", q)], tmp[("gb", q)] = off, off + size
        off += 2 * size
    for j, nnz in enumerate(cut.n_shared):
        tmp[("h", j)] = off
        off += nnz
    rec_off, r = {}, 0
    for k in records:
        rec_off[k] = r
        r += step.nnz_out(k)
    return _Layout(tmp, off, rec_off, r)


def _pass_call(cut, q, kind, W):
    """The start of a call of the driver's ``kind`` ("fused" or "rank1") pass over the
    2-row weight ``W`` with activation ``q``: its pointer arguments (open parenthesis; the
    caller adds the rest)."""
    parts = cut.act_parts[q]
    if len(parts) == 1:
        n = parts[0].numel()
        g = f"gprev[{q}]" + (f", gcur[{q}]" if kind == "fused" else "")
        return f"symmotor_{kind}_2({W}, {g}, {n}"
    ma, mb = parts[0].numel(), parts[1].numel()
    g = f"gprev[{q}], gprev[{q}] + {ma}" + (
        f", gcur[{q}], gcur[{q}] + {ma}" if kind == "fused" else "")
    return f"symmotor_{kind}_kron2_{mb}({W}, {g}, {ma}"


def _deferred_slots(cut):
    """``[(output index, position in weights)]`` of the deferred updates."""
    pos = {k: j for j, (_, k) in enumerate(cut.weights)}
    return [(k, pos[k]) for k in cut.deferred]


def _prologue(a, name, cut, lay):
    """Declarations, work sizes of the called functions, allocations."""
    a(f"CASADI_SYMBOL_EXPORT int {name}_run(casadi_int n_steps, casadi_real t0, "
      "casadi_real h, casadi_real** x, const casadi_real** p, casadi_real* rec, "
      "casadi_int* applied) {")
    a("  casadi_int sz_arg, sz_res, sz_iw, sz_w, a2, r2, i2, w2, k, i, r;")
    a("  const casadi_real** arg; casadi_real** res; casadi_int* iw;")
    a("  casadi_real *w, *tmp, *W; const casadi_real *c, *g; casadi_real t, rate;")
    a("  int flag = 0;")
    a(f"  {name}_pre_work(&sz_arg, &sz_res, &sz_iw, &sz_w);")
    for fn in ("post", "pre_a") if cut.deferred else ("post",):
        a(f"  {name}_{fn}_work(&a2, &r2, &i2, &w2);")
        a("  if (a2 > sz_arg) sz_arg = a2;")
        a("  if (r2 > sz_res) sz_res = r2;")
        a("  if (i2 > sz_iw) sz_iw = i2;")
        a("  if (w2 > sz_w) sz_w = w2;")
    a("  arg = (const casadi_real**) malloc(sizeof(casadi_real*) * (sz_arg + 1));")
    a("  res = (casadi_real**) malloc(sizeof(casadi_real*) * (sz_res + 1));")
    a("  iw = (casadi_int*) malloc(sizeof(casadi_int) * (sz_iw + 1));")
    a("  w = (casadi_real*) malloc(sizeof(casadi_real) * (sz_w + 1));")
    a(f"  tmp = (casadi_real*) malloc(sizeof(casadi_real) * {lay.n_tmp + 1});")
    a("  if (!arg || !res || !iw || !w || !tmp) flag = 2;")
    if cut.deferred:
        nd, na = len(cut.deferred), len(cut.act_parts)
        a(f"  casadi_real *gcur[{na}], *gprev[{na}], *gsw; int pend[{nd}] = {{0}};")
        for q in range(na):
            a(f"  if (tmp) {{ gcur[{q}] = tmp + {lay.tmp[('ga', q)]}; "
              f"gprev[{q}] = tmp + {lay.tmp[('gb', q)]}; }}")


def _deferred_products(a, name, cut, lay, n_in, slot):
    """``pre_a``, then each deferred weight's pass (the last step's update and this
    step's product), then ``pre``'s extra inputs."""
    tmp, acts, nd = lay.tmp, cut.act_parts, len(cut.deferred)
    r = 0
    for q, parts in enumerate(acts):
        at = 0
        for e in parts:
            a(f"    res[{r}] = gcur[{q}] + {at};")
            r, at = r + 1, at + e.numel()
    for j in range(len(cut.n_shared)):
        a(f"    res[{r + j}] = tmp + {tmp[('h', j)]};")
    a(f"    if ({name}_pre_a(arg, res, iw, w, 0)) {{ flag = 1; break; }}")
    for d, (k, j) in enumerate(_deferred_slots(cut)):
        i, q, rc = cut.weights[j][0], cut.act_of[k], tmp[("rc", k)]
        a(f"    {_pass_call(cut, q, 'fused', f'x[{slot[i]}]')}, pend[{d}], "
          f"tmp[{rc}], tmp[{rc + 1}], tmp + {tmp[('y', k)]});")
        a(f"    arg[{n_in + d}] = tmp + {tmp[('y', k)]};")
    needed = [q for q in range(len(acts)) if cut.act_needed[q]]
    for r, q in enumerate(needed):
        a(f"    arg[{n_in + nd + r}] = gcur[{q}];")
    for j in range(len(cut.n_shared)):
        a(f"    arg[{n_in + nd + len(needed) + j}] = tmp + {tmp[('h', j)]};")


def _updates(a, step, cut, lay, slot, mode):
    """Each weight's rank-one update (or, deferred, its pending ``rate c``)."""
    tmp = lay.tmp
    deferred = dict(_deferred_slots(cut))
    for j, (i, k) in enumerate(cut.weights):
        m, n = step.size1_out(k), step.size2_out(k)
        if k in deferred:  # applied in the next product's pass (or after the loop)
            d, rc = list(deferred).index(k), tmp[("rc", k)]
            a(f"    rate = tmp[{tmp[('rate', k)]}]; c = tmp + {tmp[('c', k)]};")
            a(f"    tmp[{rc}] = rate * c[0]; tmp[{rc + 1}] = rate * c[1];")
            a(f"    pend[{d}] = c[0] != 0 || c[1] != 0;")
            a(f"    if (pend[{d}]) ++applied[{j}];")
            continue
        a(f"    rate = tmp[{tmp[('rate', k)]}]; c = tmp + {tmp[('c', k)]}; "
          f"g = tmp + {tmp[('g', k)]}; W = x[{slot[i]}];")
        if m == 2 and mode == "fast":  # (rate c) g^T, two rows per lane pair
            a("    if (c[0] != 0 || c[1] != 0) {")
            a(f"      symmotor_rank1_2(W, g, {n}, rate * c[0], rate * c[1]);")
            a(f"      ++applied[{j}];")
            a("    }")
        elif m <= 4:  # factors in registers: W cannot alias them, the loop vectorises
            cs = [f"c{r}" for r in range(m)]
            a("    {")
            a("      const casadi_real " + ", ".join(f"{v} = c[{r}]" for r, v in
                                                  enumerate(cs)) + ";")
            a("      if (" + " || ".join(f"{v} != 0" for v in cs) + ") {")
            a("        casadi_real* __restrict Wr = W;")
            a("        const casadi_real* __restrict gr = g;")
            a(f"        for (i = 0; i < {n}; ++i) {{")
            for r, v in enumerate(cs):
                a(f"          Wr[{r} + i * {m}] += rate * ({v} * gr[i]);")
            a("        }")
            a(f"        ++applied[{j}];")
            a("      }")
            a("    }")
        else:
            a(f"    for (r = 0; r < {m} && c[r] == 0; ++r) {{}}")
            a(f"    if (r < {m}) {{")
            a(f"      for (i = 0; i < {n}; ++i) for (r = 0; r < {m}; ++r) "
              f"W[r + i * {m}] += rate * (c[r] * g[i]);")
            a(f"      ++applied[{j}];")
            a("    }")


def driver_source(name, step, cut, state, consts, records, i_t, mode, helpers):
    """``(source, n_rec)``: the C of ``<name>_run`` and ``<name>_run_batch`` for the cut
    ``cut`` of ``step``, and the numbers of one step's row of records.

    Parameters
    ----------
    name : str
        Prefix of the generated functions (``<name>_pre``, ``<name>_post``,
        ``<name>_pre_a`` are called).
    step : casadi.Function
        The step.
    cut : symmotor.kernel.rewrite.StepCut
        Its cut.
    state : list of tuple
        ``(input index, output index)`` of each state variable: ``x[]`` in that order.
    consts : list of int
        Constant inputs: ``p[]`` in that order.
    records : list of int
        Record outputs, in the order of a row of ``rec``.
    i_t : int
        Index of the time input.
    mode : {"reference", "fast"}
        Kernel mode.
    helpers : symmotor.kernel.helpers.Helpers
        The C helper files (the fast mode's passes).
    """
    n_in = step.n_in()
    slot = {i: pos for pos, (i, _) in enumerate(state)}  # state input -> position in x[]
    cslot = {i: pos for pos, i in enumerate(consts)}
    out_state = {k: i for i, k in state}
    lay = _layout(step, cut, state, records)
    tmp, rec_off, n_rec = lay.tmp, lay.rec_off, lay.n_rec

    def in_ptr(i):
        if i == i_t:
            return "&t"
        if i in slot:
            return f"x[{slot[i]}]"
        return f"p[{cslot[i]}]"

    lines = []
    a = lines.append
    if mode == "fast":
        a(helpers.source("fast_passes.c"))
        for mb in sorted({p[1].numel() for p in cut.act_parts if len(p) == 2}):
            a(helpers.source("fast_kron_passes.c.in").replace("@M@", str(mb)))
    _prologue(a, name, cut, lay)
    a("  for (k = 0; k < n_steps && !flag; ++k) {")
    a("    t = t0 + k * h;")
    for i in range(n_in):
        a(f"    arg[{i}] = {in_ptr(i)};")
    if cut.deferred:
        _deferred_products(a, name, cut, lay, n_in, slot)
    ro = 0
    for part, k in cut.pre_parts:
        a(f"    res[{ro}] = tmp + {tmp[(part, k)]};")
        ro += 1
    for k in cut.small:
        a(f"    res[{ro}] = tmp + {tmp[('s', k)]};")
        ro += 1
    for k in cut.pre_rec:
        a(f"    res[{ro}] = rec ? rec + k * {n_rec} + {rec_off[k]} : 0;")
        ro += 1
    a(f"    if ({name}_pre(arg, res, iw, w, 0)) {{ flag = 1; break; }}")
    _updates(a, step, cut, lay, slot, mode)
    for i in range(n_in):
        a(f"    arg[{i}] = {in_ptr(i)};")
    in_place = {k for _, k in cut.weights}
    for q, k in enumerate(cut.cut_keys):
        ptr = f"x[{slot[out_state[k]]}]" if k in in_place else f"tmp + {tmp[('s', k)]}"
        a(f"    arg[{n_in + q}] = {ptr};")
    for q, k in enumerate(cut.post_out):
        if k in out_state:
            a(f"    res[{q}] = tmp + {tmp[('s', k)]};")
        else:
            a(f"    res[{q}] = rec ? rec + k * {n_rec} + {rec_off[k]} : 0;")
    a(f"    if ({name}_post(arg, res, iw, w, 0)) {{ flag = 1; break; }}")
    for k in cut.small + [k for k in cut.post_out if k in out_state]:
        nnz = step.nnz_out(k)
        if nnz:
            a(f"    memcpy(x[{slot[out_state[k]]}], tmp + {tmp[('s', k)]}, "
              f"{nnz} * sizeof(casadi_real));")
    if cut.deferred:
        for q in range(len(cut.act_parts)):
            a(f"    gsw = gcur[{q}]; gcur[{q}] = gprev[{q}]; gprev[{q}] = gsw;")
    a("  }")
    for d, (k, j) in enumerate(_deferred_slots(cut)):  # the last step's updates
        i, q, rc = cut.weights[j][0], cut.act_of[k], tmp[("rc", k)]
        a(f"  if (!flag && pend[{d}]) {_pass_call(cut, q, 'rank1', f'x[{slot[i]}]')}, "
          f"tmp[{rc}], tmp[{rc + 1}]);")
    a("  free(arg); free(res); free(iw); free(w); free(tmp);")
    a("  return flag;")
    a("}")
    a(f"CASADI_SYMBOL_EXPORT void {name}_run_batch(casadi_int B, casadi_int nx, "
      "casadi_int np, casadi_int n_steps, casadi_real t0, casadi_real h, casadi_real** x, "
      "const casadi_real** p, casadi_real** rec, casadi_int* applied, int* flags) {")
    a("  casadi_int b;  /* independent chains, one after the other */")
    a("  for (b = 0; b < B; ++b)")
    a(f"    flags[b] = {name}_run(n_steps, t0, h, x + b * nx, p + b * np, rec[b], "
      f"applied + b * {max(len(cut.weights), 1)});")
    a("}")
    return "\n".join(lines) + "\n", n_rec
