import argparse
import json
import sys

import numpy as np

from .cases import CASES, MESHES, run_case


def _default(o):
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    raise TypeError(type(o))


def strict(o):
    """The same data with every non-finite float as None, so the file is strict JSON
    (the Rust side reads it with serde_json, which refuses NaN and Infinity)."""
    if isinstance(o, dict):
        return {k: strict(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [strict(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if np.isfinite(o) else None
    return o


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m ecap_fe",
                                 description="Steady rigid-viscoplastic FE reference for 2D ECAP")
    ap.add_argument("--case", choices=sorted(CASES), action="append")
    ap.add_argument("--all", action="store_true", help="run the reference set")
    ap.add_argument("--mesh", default="coarse", choices=sorted(MESHES))
    ap.add_argument("--can-thickness", type=float, default=0.001)
    ap.add_argument("--phi", type=float, default=90.0)
    ap.add_argument("--psi", type=float, default=0.0,
                    help="outer-corner arc angle Psi (Iwahashi), degrees; 0 = sharp")
    ap.add_argument("--friction-m", type=float, default=0.0,
                    help="Tresca friction factor m on all die walls (regularised); 0 = frictionless")
    ap.add_argument("--er", type=float, default=1e-2, help="regularisation er / (V/W)")
    ap.add_argument("--lines", type=int, default=60)
    ap.add_argument("--out")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    runs = []
    if a.all:
        for c in ("segal", "mg_bare_pp", "fe_can_pp", "al_can_pp", "cu_can_pp",
                  "mg_bare", "fe_can", "al_can"):
            runs.append((c, a.can_thickness, a.phi))
    for c in a.case or []:
        runs.append((c, a.can_thickness, a.phi))
    if not runs:
        ap.error("give --case NAME or --all")
    results = []
    for c, t, phi in runs:
        r, _ = run_case(c, mesh=a.mesh, can_thickness=t, phi=phi, er_rel=a.er,
                        n_lines=a.lines, verbose=not a.quiet, psi_arc=a.psi,
                        friction_m=a.friction_m)
        results.append(r)
        if a.out:
            with open(a.out, "w") as f:
                json.dump(strict(results if len(runs) > 1 else results[0]), f, indent=1, default=_default, allow_nan=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
