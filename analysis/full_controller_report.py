"""Equilibrium and eigenvalue report of the full controller (chapter 8 extended).

Runs the library's ``full_controller`` section (which trains or loads the task modules in
``--out``, exactly as ``symmotor reproduce`` does) and writes
``<report-dir>/full_controller_report.md``: tables of the state layout and the
structurally neutral directions, the at-rest equilibrium, the complete at-rest spectrum
with block attribution, the boundary-layer case, the arm alone, the periodic reaching
cycle and the cycle-map multipliers, and the verdict; the PNG spectra and block heat map
are the section's figures (``<out>/figures``), plus a heat map of the periodic cycle's
monodromy block. No model code lives here: every number comes from
:mod:`symmotor.analysis.atrest` and :mod:`symmotor.analysis.cyclemap` through the section.

Usage::

    python analysis/full_controller_report.py [--out out] [--quick] [--report-dir DIR]
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

import symmotor.reproduce.sections  # noqa: F401  (registers the sections)
from symmotor.util.plotting import plt
from symmotor.reproduce.report import run_sections
from symmotor.util.io import write_atomic

BLOCKS = ("arm", "w1", "w2", "v1", "v2", "lambda", "sigma2")


def _c(z):
    """Format [re, im] as a complex number."""
    re, im = z
    return f"{re:.4g}" if abs(im) < 1e-12 else f"{re:.4g} {'+' if im >= 0 else '-'} {abs(im):.4g}j"


def _table(head, rows):
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    return out + [""]


def _monodromy_fig(block, path):
    M = np.asarray(block["matrix"])
    names = [f"{b}{i + 1}" for b in block["blocks"] for i in range(M.shape[0] // len(block["blocks"]))]
    fig, ax = plt.subplots(figsize=(4.5, 3.8))
    im = ax.imshow(M, cmap="RdBu_r", vmin=-np.abs(M).max(), vmax=np.abs(M).max())
    ax.set_xticks(range(len(names)), names, fontsize=8)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            ax.text(j, i, f"{M[i, j]:.3g}", ha="center", va="center", fontsize=7)
    fig.colorbar(im, ax=ax)
    ax.set_title("monodromy of the periodic gating cycle", fontsize=9)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def render(r, fig_rel):
    """Markdown of one ``full_controller`` result dict.

    Parameters
    ----------
    r : dict
        ``results["full_controller"]``.
    fig_rel : str
        Relative path from the report to the figures folder.
    """
    L = ["# Full controller: equilibria and eigenvalues", "",
         f"State dimension {r['state_dim']} ({r['size']['fd_nodes']}-node forward and "
         f"{r['size']['id_nodes']}-node inverse nets, two modules"
         f"{', quick mode' if r['size']['quick'] else ''}); wall time {r['wall_s']:.1f} s "
         f"({', '.join(f'{k} {v:.1f} s' for k, v in r['timing_s'].items())}).", "",
         "## Verdict", "", r["verdict"], "", "## State layout", ""]
    L += _table(["block", "size", "structurally neutral (analytic)"],
                [(b, v["size"], v.get("neutral_analytic", "-")) for b, v in r["blocks"].items()])
    L += [r["blocks"]["w1"].get("neutral_analytic_note", ""), ""]
    rest = r["at_rest"]["task4_pair"]
    L += ["## At rest (home posture, x_d = home, continuous form)", ""]
    if not rest.get("found"):
        L += [f"No equilibrium: {rest.get('error')}", ""]
    else:
        eq = rest["equilibrium"]
        L += _table(["quantity", "value"], [
            ("max |F| at the equilibrium", f"{eq['residual']:.2e}"),
            ("lambda", " / ".join(f"{v:.6f}" for v in eq["lambda"])),
            ("sigma^2", " / ".join(f"{v:.4g}" for v in eq["sigma2"])),
            ("module errors |xdd - xdd_hat_i| [m/s^2]",
             " / ".join(f"{v:.4g}" for v in eq["module_errors"])),
            ("|v1 - v2|, |w1 - w2|", f"{rest['v_difference']:.4g}, {rest['w_difference']:.4g}"),
            ("weights moved by Newton", f"{eq['weight_change']:.3g}"),
            ("held fixed", eq["fixed"])])
        e = r["eigen"]
        L += _table(["stable", "neutral", "unstable", "method", "checks"],
                    [(e["n_stable"], e["n_neutral"], e["n_unstable"], e["method"],
                      ", ".join(f"{k} {v:.2g}" if isinstance(v, float) else f"{k} {v}"
                                for k, v in e["checks"].items()
                                if not isinstance(v, list)))])
        spec = rest["spectrum"]
        names = [b for b in BLOCKS if b in spec["blocks"]]
        rows = []
        for z, kind, sh in zip(spec["reduced"], spec["kinds"], spec["shares"]):
            d = dict(zip(spec["blocks"], sh))
            rows.append([_c(z), kind] + [f"{d[b]:.2f}" for b in names])
        L += ["Complete spectrum: the eigenvalues of S = D J^ below, and "
              f"{spec['n'] - spec['m']} structural zeros.", ""]
        L += _table(["eigenvalue", "kind"] + names, rows)
        L += ["Responsibility directions (lambda share >= 0.5): "
              + "; ".join(f"{_c(m['value'])} ({m['kind']})"
                          for m in rest["lambda_block"]["modes"]), ""]
        lay = rest["boundary_layers_on"]
        L += [f"Boundary layers on: |weight rows of A d| = {lay['weight_row_norm']:.1g}; "
              f"{lay['counts']['neutral']} neutral of {r['state_dim']} "
              f"({lay['n_weight_zeros']} weights), core eigenvalues "
              + ", ".join(_c(z) for z in lay["core_eigenvalues"]) + ".", ""]
        L += _table(["arm alone, learning frozen: lambda", "eigenvalues", "stable"],
                    [(a["lambda"], ", ".join(_c(z) for z in a["eigenvalues"]), a["stable"])
                     for a in rest["arm_alone"]])
        for key, title in (("task4_pair_b_c20", "same pair, b_c = 20 N s/m"),
                           ("task3_modules", "task-3 modules")):
            o = r["at_rest"].get(key, {})
            if o.get("found"):
                L += [f"{title}: lambda {np.round(o['equilibrium']['lambda'], 6).tolist()}, "
                      f"counts {o['spectrum']['counts']}, leading "
                      + ", ".join(_c(z) for z in o["spectrum"]["reduced"][:4]) + ".", ""]
            else:
                L += [f"{title}: {o.get('error', 'not computed')}", ""]
        L += [f"![spectrum]({fig_rel}/full_controller_spectrum.png)", "",
              f"![blocks]({fig_rel}/full_controller_blocks.png)", ""]
    am = r["along_motion"]
    L += ["## Along motion (context one, one cycle of the 8 reaches)", ""]
    if "error" in am:
        L += [am["error"], ""]
        return "\n".join(L) + "\n"
    rows = []
    for key, title in (("periodic_cycle", "periodic gating cycle, weights frozen"),
                       ("periodic_cycle_sigma2_frozen", "same, sigma^2 frozen")):
        pc = am[key]
        if "error" in pc:
            rows.append((title, "-", "-", pc["error"]))
        else:
            rows.append((title, " / ".join(f"{v:.4f}" for v in pc["lambda"]),
                         " / ".join(f"{v:.4g}" for v in pc.get("sigma2", [])),
                         ", ".join(_c(z) for z in pc["multipliers"])))
    L += _table(["cycle", "lambda", "sigma^2", "Floquet multipliers"], rows)
    L += [am["floquet_note"], ""]
    lr = am["learning"]
    rows = []
    for key, title in (("half", ".5/.5"), ("partitioned", "partitioned")):
        s = lr[key]
        conv = f"{s['converged']}" + ("" if s.get("arnoldi_converged", True)
                                      else " (ARPACK budget ran out)")
        rows.append((title, " / ".join(f"{v:.3f}" for v in s["lambda"]),
                     ", ".join(_c(z) for z in s["multipliers"]),
                     ", ".join(_c(z) for z in s["averaged"]), conv, s["products"]))
    L += ["Learning on: leading multipliers of the cycle map (Arnoldi, largest |mu|) and the "
          "averaged exponents log(mu)/T:", ""]
    L += _table(["state", "lambda", "multipliers mu", "log(mu)/T [1/s]", "converged",
                 "products"], rows)
    for key in ("from_half", "from_partitioned"):
        lam = lr[key]["lambda"]
        L += [f"lambda over {len(lam) - 1} cycles {key.replace('_', ' ')}: "
              + ", ".join(f"{v[0]:.3f}" for v in lam[:: max(1, len(lam) // 10)]), ""]
    L += [f"![lambda]({fig_rel}/full_controller_lambda_cycles.png)", "",
          f"![monodromy]({fig_rel}/full_controller_monodromy.png)", ""]
    return "\n".join(L) + "\n"


def main(argv=None):
    """Run the section and write the report.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments.
    """
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="out", help="reproduce output folder (models, "
                    "checkpoints, figures); trained or loaded there")
    ap.add_argument("--quick", action="store_true", help="small nets, seconds")
    ap.add_argument("--report-dir", default=None,
                    help="where the markdown goes (default: <out>/analysis)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    out = Path(args.out)
    rep = Path(args.report_dir) if args.report_dir else out / "analysis"
    results, _ = run_sections(["full_controller"], out, quick=args.quick, seed=args.seed)
    r = results["full_controller"]
    pc = r["along_motion"].get("periodic_cycle", {})
    if "matrix" in pc:
        _monodromy_fig(pc, out / "figures" / "full_controller_monodromy.png")
    rel = os.path.relpath(out / "figures", rep)
    write_atomic(rep / "full_controller_report.md", render(r, rel))
    print(f"wrote {rep / 'full_controller_report.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
