"""Markdown summary table of a results JSON: python -m ecap_fe.table reference.json"""
import json
import sys


def fmt(x, f="{:.3f}"):
    return "-" if x is None else f.format(x)


def rows(entries):
    out = ["| case | t mm | Φ | mesh (n, dofs) | p/2k_Mg | σm Mg MPa | η Mg | σ1/σeq Mg | σm can | η can | σ1/σeq can "
           "| FB σm | ε̄ Mg floor/mid/inner (median) | C-L Mg max floor/mid/inner | ε̄ can median | C-L can max | conv | its | res | wall s |",
           "|" + "---|" * 20]
    for e in entries:
        spc = e["shear_plane"]["core"]["plastic"] or {}
        spa = (e["shear_plane"].get("can") or {}).get("plastic") or {}
        th = e["streamline_thirds"]["core"]
        tc = e["streamline_thirds"]["can"]
        em = "/".join(fmt(th[k]["strain_median"]) if th[k] else "-" for k in ("floor", "middle", "inner"))
        cm = "/".join(fmt(th[k]["cl_max"]) if th[k] else "-" for k in ("floor", "middle", "inner"))
        cans = [tc[k] for k in ("floor", "middle", "inner") if tc[k]]
        ecan = "/".join(fmt(c["strain_median"]) for c in cans) if cans else "-"
        clcan = "/".join(fmt(c["cl_max"]) for c in cans) if cans else "-"
        conv = e["converged"] and e.get("newton_converged", True)
        out.append("| " + " | ".join([
            e["case"], f"{e['can_thickness']*1e3:.1f}", f"{e['phi_deg']:.0f}",
            f"{e['mesh']['mesh_name']} ({e['mesh']['n_cross']}, {e['mesh']['n_velocity_dofs']})",
            fmt(e["punch_pressure_over_2k_core"], "{:.4f}"),
            fmt(spc.get("sigma_m", None) and spc["sigma_m"] / 1e6, "{:.1f}"), fmt(spc.get("eta")),
            fmt(spc.get("s1_over_seq")),
            fmt(spa.get("sigma_m", None) and spa["sigma_m"] / 1e6, "{:.1f}"), fmt(spa.get("eta")),
            fmt(spa.get("s1_over_seq")),
            fmt(e["force_balance_sigma_m"] / 1e6, "{:.1f}"), em, cm, ecan, clcan,
            "yes" if conv else "NO", str(e["newton_iterations"]), f"{e['residual_rel']:.1e}",
            f"{e['wall_time_s']:.0f}"]) + " |")
    return "\n".join(out)


def main():
    d = json.load(open(sys.argv[1]))
    entries = d["entries"] if isinstance(d, dict) and "entries" in d else (d if isinstance(d, list) else [d])
    print(rows(entries))


if __name__ == "__main__":
    main()
