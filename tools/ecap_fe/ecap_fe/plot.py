"""fields.png: sigma_m, sigma_1/sigma_eq and accumulated strain for the bare and the
iron-canned perfectly plastic cases.  python -m ecap_fe.plot [--mesh medium] [--out fields.png]"""
import argparse

import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import matplotlib.tri as mtri
from skfem import LinearForm, asm

from .cases import run_case


@LinearForm
def _lf(v, w):
    return w['f'] * v


def nodal(s, f_qp):
    ones = asm(_lf, s.bp, f=np.ones_like(f_qp))
    return asm(_lf, s.bp, f=f_qp) / ones


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default="medium")
    ap.add_argument("--out", default="fields.png")
    a = ap.parse_args(argv)
    fig, axs = plt.subplots(2, 3, figsize=(16, 9))
    for row, case in enumerate(("mg_bare_pp", "fe_can_pp")):
        r, s = run_case(case, mesh=a.mesh, n_lines=20, verbose=True)
        f = s.qp_fields()
        m = s.mesh
        tri = mtri.Triangulation(m.p[0] * 1e3, m.p[1] * 1e3, m.t.T)
        sm = nodal(s, f['sm']) / 1e6
        plastic = f['seq'] >= 0.9 * f['sy']
        ratio = np.where(plastic, f['s1'] / np.maximum(f['seq'], 1e-30), np.nan)
        r1 = nodal(s, np.nan_to_num(ratio, nan=0.0))
        wpl = nodal(s, plastic.astype(float))
        r1 = np.where(wpl > 0.5, nodal(s, np.nan_to_num(ratio, nan=0.0) ) / np.maximum(wpl, 1e-12), np.nan)
        eps = s.eps_nodal
        for col, (val, title, cmap, lim) in enumerate([
                (sm, r"$\sigma_m$ [MPa]", "RdBu_r", (-350, 150)),
                (r1, r"$\sigma_1/\sigma_{eq}$ (plastic points only)", "RdBu_r", (-1, 1)),
                (eps, r"$\bar\varepsilon$ (SUPG transport)", "viridis", (0, 1.6))]):
            ax = axs[row, col]
            v = np.ma.masked_invalid(val)
            norm = (matplotlib.colors.TwoSlopeNorm(vmin=lim[0], vcenter=0.0, vmax=lim[1])
                    if cmap == "RdBu_r" else matplotlib.colors.Normalize(lim[0], lim[1]))
            tc = ax.tripcolor(tri, v.filled(np.nan), shading="gouraud", cmap=cmap, norm=norm)
            ax.plot([0, s.geom.S[0] * 1e3], [0, s.geom.S[1] * 1e3], "k--", lw=0.6)
            if s.psi is not None:
                psi1 = nodal(s, f['psi'])
                ax.tricontour(tri, psi1 / (s.V * s.W), levels=[s.t / s.W, 1 - s.t / s.W],
                              colors="k", linewidths=0.6)
            ax.set_aspect("equal")
            ax.set_title(f"{case}: {title}")
            ax.set_xlabel("x [mm]")
            plt.colorbar(tc, ax=ax, shrink=0.8)
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)


if __name__ == "__main__":
    main()
