"""Produce reference.json: python -m ecap_fe.reference [--out reference.json] [--plan NAME]"""
import argparse
import json
import os
import time

from .cases import run_case
from .__main__ import _default, strict

PLAN = [
    # (case, mesh, can_thickness, phi, er_rel[, outer-arc Psi])
    ("segal", "medium", 0.001, 90, 1e-2),
    ("mg_bare_pp", "medium", 0.001, 90, 1e-2),
    ("fe_can_pp", "medium", 0.001, 90, 1e-2),
    ("al_can_pp", "medium", 0.001, 90, 1e-2),
    ("cu_can_pp", "medium", 0.001, 90, 1e-2),
    ("segal", "fine", 0.001, 90, 1e-2),
    ("fe_can_pp", "fine", 0.001, 90, 1e-2),
    ("segal", "coarse", 0.001, 90, 1e-2),
    ("fe_can_pp", "coarse", 0.001, 90, 1e-2),
    ("mg_bare", "coarse", 0.001, 90, 1e-2),
    ("fe_can", "coarse", 0.001, 90, 1e-2),
    ("mg_bare_pp", "medium", 0.001, 120, 1e-2),
    ("fe_can_pp", "medium", 0.0005, 90, 1e-2),
    ("fe_can_pp", "medium", 0.002, 90, 1e-2),
    ("al_can", "coarse", 0.001, 90, 1e-2),
    ("fe_can_pp", "medium", 0.001, 120, 1e-2),
    ("mg_bare_pp", "medium", 0.001, 90, 1e-2, 90.0),
    ("fe_can_pp", "medium", 0.0015, 90, 1e-2),
    ("segal", "medium", 0.001, 90, 1e-3),
    ("mg_bare", "medium", 0.001, 90, 1e-2),
    ("fe_can", "medium", 0.001, 90, 1e-2),
    ("al_can", "medium", 0.001, 90, 1e-2),
]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="reference.json")
    ap.add_argument("--skip-existing", action="store_true")
    a = ap.parse_args(argv)
    data = {"entries": []}
    if a.skip_existing and os.path.exists(a.out):
        data = json.load(open(a.out))
    done = {(e["case"], e["mesh"]["mesh_name"], e["can_thickness"], e["phi_deg"],
             round(e["er_rel_to_V_over_W"], 8), float(e.get("psi_arc_deg", 0.0)))
            for e in data["entries"]}
    for item in PLAN:
        case, mesh, t, phi, er = item[:5]
        psi_arc = item[5] if len(item) > 5 else 0.0
        key = (case, mesh, t if case not in ("segal", "mg_bare_pp", "mg_bare") else 0.0,
               float(phi), round(er, 8), float(psi_arc))
        if key in done:
            continue
        r, _ = run_case(case, mesh=mesh, can_thickness=t, phi=phi, er_rel=er, verbose=True,
                        psi_arc=psi_arc)
        data["entries"].append(r)
        data["generated"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        with open(a.out + ".tmp", "w") as f:
            json.dump(strict(data), f, indent=1, default=_default, allow_nan=False)
        os.replace(a.out + ".tmp", a.out)


if __name__ == "__main__":
    main()
