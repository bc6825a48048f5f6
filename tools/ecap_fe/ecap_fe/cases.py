"""Case definitions and the per-case driver producing a JSON-able dict."""
import time
import numpy as np

from .mesh import Geometry, build_mesh, refine_corners
from .solver import ECAPSolver, Material
from .streamlines import trace_streamlines, aggregate_thirds, shear_plane_stats, shear_plane_line

PP_STRAIN = 0.58  # strain at which perfectly plastic values are taken

MATERIALS = {
    "mg": dict(name="pure_mg_cockcroft_latham", A=45e6, B=110e6, n=0.16),
    "fe": dict(name="armco_iron_jc1985", A=175e6, B=380e6, n=0.32),
    "al": dict(name="al2024_t351_jc1985", A=345e6, B=462e6, n=0.25),
    "cu": dict(name="ofhc_copper_jc1983", A=90e6, B=292e6, n=0.31),
}

# name -> (core, can, hardening)
CASES = {
    "segal": ("segal", None, False),
    "mg_bare_pp": ("mg", None, False),
    "mg_bare": ("mg", None, True),
    "fe_can_pp": ("mg", "fe", False),
    "fe_can": ("mg", "fe", True),
    "al_can_pp": ("mg", "al", False),
    "al_can": ("mg", "al", True),
    "cu_can_pp": ("mg", "cu", False),
    "cu_can": ("mg", "cu", True),
}

# name -> (n_cross, corner refinement levels, corner refinement radius in h)
MESHES = {
    "coarse": (8, 2, 1.5),
    "medium": (12, 3, 2.0),
    "fine": (16, 3, 2.0),
    "xfine": (24, 3, 2.0),
}


def make_material(key, hardening):
    if key == "segal":
        return Material("segal_ideal", 45e6, hardening=False)
    d = MATERIALS[key]
    return Material(d["name"], d["A"], d["B"], d["n"], pp_strain=PP_STRAIN, hardening=hardening)


def make_mesh(geom, mesh="coarse"):
    n, lev, rad = MESHES[mesh] if isinstance(mesh, str) else mesh
    m = build_mesh(geom, n)
    m = refine_corners(m, geom, geom.W / n, levels=lev, radius=rad)
    return m, dict(n_cross=n, corner_levels=lev, corner_radius_h=rad)


def force_balance(core, can, t, W, phi=90.0):
    """Exit-block force balance along the exit direction (frictionless walls, free exit,
    pure shear tau = k on the straight plane O-C, sigma_n = sigma_m there):
    sigma_m = -cot(phi/2) * sum(l_i/L) k_i, k = sigma_Y/sqrt(3) (pp values).
    For phi = 90 deg: -sum(l_i/L) k_i."""
    c = 1.0 / np.tan(np.radians(phi) / 2.0)
    kc = core.pp / np.sqrt(3)
    if can is None or t <= 0:
        return -c * kc
    kk = can.pp / np.sqrt(3)
    f = 2 * t / W
    return -c * (f * kk + (1 - f) * kc)


def iwahashi_strain(phi_deg, psi_deg):
    """Iwahashi et al. (1996) upper-bound strain per pass."""
    a = np.radians(phi_deg / 2 + psi_deg / 2)
    return (2 / np.tan(a) + np.radians(psi_deg) / np.sin(a)) / np.sqrt(3)


def run_case(name, mesh="coarse", can_thickness=0.001, phi=90.0, er_rel=1e-2,
             n_lines=60, verbose=True, W=0.010, geom_kw=None, psi_arc=0.0, friction_m=0.0):
    t0 = time.time()
    core_key, can_key, hard = CASES[name]
    core = make_material(core_key, hard)
    can = make_material(can_key, hard) if can_key else None
    t = can_thickness if can is not None else 0.0
    geom = Geometry(W=W, phi_deg=phi, psi_deg=psi_arc, **(geom_kw or {}))
    m, mesh_info = make_mesh(geom, mesh)
    s = ECAPSolver(m, geom, core, can, t, er_rel=er_rel, verbose=verbose, friction_m=friction_m)
    mesh_info.update(n_elements=int(m.t.shape[1]), n_velocity_dofs=int(s.bv.N),
                     n_pressure_dofs=int(s.bp.N),
                     mesh_name=mesh if isinstance(mesh, str) else "custom")
    info = s.solve()
    pp = s.punch_pressure(s.u, s.p, s.sy, s.er)
    diss = s.power(s.u, s.sy, s.er)
    k_core = core.pp / np.sqrt(3)
    sp = shear_plane_stats(s)
    spl = shear_plane_line(s)
    lines, nsteps = trace_streamlines(s, n_lines=n_lines)
    thirds = aggregate_thirds(lines, W)
    fb = force_balance(core, can, t, W, phi)
    res = dict(
        case=name, phi_deg=phi, psi_arc_deg=psi_arc, friction_tresca_m=friction_m, can_thickness=t, W=W, V=s.V,
        geometry=dict(y_in=geom.y_in, L_out=geom.L_out, outer_corner=list(map(float, geom.C)),
                      shear_plane_end=list(map(float, geom.S)),
                      arc_radius=(float(geom.arc['radius']) if geom.arc else 0.0)),
        iwahashi_strain=float(iwahashi_strain(phi, psi_arc)),
        core=core.to_dict(), can=(can.to_dict() if can else None),
        hardening=hard,
        mesh=mesh_info,
        er=info["er"], er_rel_to_V_over_W=info["er_rel"],
        newton_iterations=info["newton_iterations"], outer_iterations=info["outer_iterations"],
        newton_converged=info["newton_converged"], newton_last_step=info["newton_last_step"],
        converged=bool(info["outer_converged"]), residual_rel=info["residual_rel"],
        outer_history=[{k: float(v) for k, v in h.items()} for h in info["outer_history"]],
        punch_pressure=float(pp), punch_pressure_from_power=float(diss / (s.V * W)),
        two_k_core=float(2 * k_core), punch_pressure_over_2k_core=float(pp / (2 * k_core)),
        shear_plane=sp, shear_plane_line=spl,
        force_balance_sigma_m=float(fb),
        streamlines=lines, streamline_steps=int(nsteps), streamline_thirds=thirds,
        wall_time_s=time.time() - t0,
    )
    if verbose:
        print(summary_line(res), flush=True)
    return res, s


def summary_line(r):
    sp = r["shear_plane"]["core"]["plastic"] or r["shear_plane"]["core"]["all"]
    th = r["streamline_thirds"]["core"]
    st = " ".join(f"{k}:{th[k]['strain_median']:.3f}/{th[k]['cl_max']:.3f}" for k in ("floor", "middle", "inner")
                  if th[k])
    return (f"{r['case']} t={r['can_thickness']*1e3:.1f}mm phi={r['phi_deg']:.0f} "
            f"Psi={r.get('psi_arc_deg', 0):.0f} (Iwahashi {r.get('iwahashi_strain', 0):.3f}) mesh={r['mesh']['mesh_name']}: "
            f"p/2k={r['punch_pressure_over_2k_core']:.4f} sm={sp['sigma_m']/1e6:.1f}MPa "
            f"eta={sp['eta']:.3f} s1/seq={sp['s1_over_seq']:.3f} FB={r['force_balance_sigma_m']/1e6:.1f} "
            f"strain/CLmax {st} its={r['newton_iterations']} conv={r['converged']} "
            f"t={r['wall_time_s']:.0f}s")
