"""Streamline tracing on the FE interpolant and shear-plane statistics."""
import numpy as np


class Probe:
    """Values and gradients of FE fields at arbitrary points."""

    def __init__(self, solver):
        self.s = solver
        self.finder2 = solver.mesh.element_finder(mapping=solver.b2.mapping)

    def find(self, X):
        """Element containing each point; points on edges / round-off outside are
        retried with tiny perturbations."""
        try:
            return self.finder2(*X)
        except ValueError:
            pass
        d = 1e-7 * self.s.W
        cells = np.empty(X.shape[1], dtype=np.int64)
        for i in range(X.shape[1]):
            for dx, dy in ((0, 0), (d, 0), (0, d), (-d, 0), (0, -d), (d, d), (-d, -d), (d, -d), (-d, d)):
                try:
                    cells[i] = self.finder2(np.array([X[0, i] + dx]), np.array([X[1, i] + dy]))[0]
                    break
                except ValueError:
                    continue
            else:
                raise ValueError(f"point {X[:, i]} outside the mesh")
        return cells

    def _eval(self, basis, X, coef, grad=False):
        cells = self.find(X)
        pts = basis.mapping.invF(X[:, :, np.newaxis], tind=cells)
        val = np.zeros(X.shape[1])
        gx = np.zeros(X.shape[1])
        gy = np.zeros(X.shape[1])
        dofs = basis.element_dofs[:, cells]
        for k in range(basis.Nbfun):
            df = basis.elem.gbasis(basis.mapping, pts, k, tind=cells)[0]
            c = coef[dofs[k]]
            val += df.value[:, 0] * c
            if grad:
                gx += df.grad[0][:, 0] * c
                gy += df.grad[1][:, 0] * c
        return val, gx, gy

    def fields(self, X):
        s = self.s
        ux, uxx, uxy = self._eval(s.b2, X, s.u[s.ix], grad=True)
        uy, uyx, uyy = self._eval(s.b2, X, s.u[s.iy], grad=True)
        p, _, _ = self._eval(s.bp, X, s.p)
        return ux, uy, uxx, uxy, uyx, uyy, p


def trace_streamlines(solver, n_lines=60, ds_fine=None, ds_coarse=None, margin=None,
                      max_steps=20000):
    """RK4 streamline integration from the inlet, simultaneously for all lines.

    Integrates dx/dt = v, d(eps)/dt = e_eq = sqrt(2/3 D:D),
    d(CL)/dt = <sigma_1>/sigma_eq * e_eq, where along each line the local flow stress
    sigma_Y(eps) uses the line's own material and accumulated strain.
    Step: time step dt = ds/|v| with ds = ds_fine within 0.2 W of the shear plane
    (band and both corners) and ds_coarse elsewhere (rigid translation)."""
    s = solver
    g = s.geom
    W, V = s.W, s.V
    ds_fine = W / 400 if ds_fine is None else ds_fine
    ds_coarse = W / 40 if ds_coarse is None else ds_coarse
    margin = 0.1 * W if margin is None else margin
    pr = Probe(s)
    x0 = -W + (np.arange(n_lines) + 0.5) * W / n_lines
    psi0 = V * (x0 + W)
    is_can = s.can_mask(psi0) if s.can is not None else np.zeros(n_lines, bool)
    X = np.vstack([x0, np.full(n_lines, g.y_in - 0.01 * W)])
    eps = np.zeros(n_lines)
    cl = np.zeros(n_lines)
    alive = np.ones(n_lines, bool)
    er = s.er
    delta = 1e-4 * W

    def sy_of(eps_, idx):
        out = s.core.sy(eps_)
        if s.can is not None:
            out = np.where(is_can[idx], s.can.sy(eps_), out)
        return out

    def rhs(Xa, epsa, idx):
        Xa = g.clip(Xa, delta)
        ux, uy, uxx, uxy, uyx, uyy, p = pr.fields(Xa)
        d11, d22, d12 = uxx, uyy, 0.5 * (uxy + uyx)
        DD = d11 ** 2 + d22 ** 2 + 2 * d12 ** 2
        eeq = np.sqrt(2.0 / 3.0 * DD)
        e = np.sqrt(2.0 / 3.0 * DD + er ** 2)
        sy = sy_of(epsa, idx)
        mu = sy / (3 * e)
        s11, s22, s12 = 2 * mu * d11, 2 * mu * d22, 2 * mu * d12
        R = np.sqrt((0.5 * (s11 - s22)) ** 2 + s12 ** 2)
        s1 = np.maximum(-p + 0.5 * (s11 + s22) + R, -p)
        # <s1>/seq * eeq with seq = sy*eeq/e
        dcl = np.maximum(s1, 0.0) * e / sy
        return np.vstack([ux, uy]), eeq, dcl

    steps = 0
    while alive.any() and steps < max_steps:
        idx = np.nonzero(alive)[0]
        Xa = X[:, idx]
        ea = eps[idx]
        ca = cl[idx]
        v1, e1, c1 = rhs(Xa, ea, idx)
        sp = np.maximum(np.linalg.norm(v1, axis=0), 1e-6 * V)
        near = g.dist_to_shear_plane(Xa) < 0.2 * W
        dt = np.where(near, ds_fine, ds_coarse) / sp
        v2, e2, c2 = rhs(Xa + 0.5 * dt * v1, ea + 0.5 * dt * e1, idx)
        v3, e3, c3 = rhs(Xa + 0.5 * dt * v2, ea + 0.5 * dt * e2, idx)
        v4, e4, c4 = rhs(Xa + dt * v3, ea + dt * e3, idx)
        X[:, idx] = g.clip(Xa + dt / 6 * (v1 + 2 * v2 + 2 * v3 + v4), delta)
        eps[idx] = ea + dt / 6 * (e1 + 2 * e2 + 2 * e3 + e4)
        cl[idx] = ca + dt / 6 * (c1 + 2 * c2 + 2 * c3 + c4)
        sco, q = g.exit_coords(X[:, idx])
        done = g.in_exit_side(X[:, idx]) & (sco >= g.L_out - margin)
        alive[idx[done]] = False
        steps += 1
    sco, q = g.exit_coords(X)
    lines = []
    for i in range(n_lines):
        lines.append(dict(x_inlet=float(x0[i]), exit_q=float(q[i]), exit_y=float(-q[i]),
                          material=('can' if is_can[i] else 'core'),
                          strain=float(eps[i]), cockcroft_latham=float(cl[i]),
                          finished=bool(not alive[i])))
    return lines, steps


def aggregate_thirds(lines, W):
    out = {}
    names = [("floor", 2 * W / 3, W + 1e-12), ("middle", W / 3, 2 * W / 3), ("inner", -1e-12, W / 3)]
    for mat in ("core", "can"):
        dm = {}
        for name, lo, hi in names:
            sel = [l for l in lines if l['material'] == mat and lo <= l['exit_q'] < hi]
            if not sel:
                dm[name] = None
                continue
            e = np.array([l['strain'] for l in sel])
            c = np.array([l['cockcroft_latham'] for l in sel])
            dm[name] = dict(n=len(sel), strain_median=float(np.median(e)), strain_max=float(e.max()),
                            strain_min=float(e.min()),
                            cl_median=float(np.median(c)), cl_max=float(c.max()))
        out[mat] = dm
    return out


def wmedian(v, w):
    if len(v) == 0:
        return None
    o = np.argsort(v)
    cw = np.cumsum(w[o])
    return float(v[o][np.searchsorted(cw, 0.5 * cw[-1])])


def shear_plane_stats(solver, band=1e-3, plastic_frac=0.9):
    """Area-weighted medians over quadrature points within `band` of the shear plane,
    per material; 'plastic' restricts to points with sigma_eq >= plastic_frac*sigma_Y."""
    f = solver.qp_fields()
    g = solver.geom
    X = np.stack([f['x'].ravel(), f['y'].ravel()])
    d = g.dist_to_shear_plane(X)
    sel = d <= band
    if f['psi'] is not None:
        can = solver.can_mask(f['psi'].ravel())
    else:
        can = np.zeros(X.shape[1], bool)
    sm = f['sm'].ravel()
    seq = np.maximum(f['seq'].ravel(), 1e-30)
    s1 = f['s1'].ravel()
    w = f['w'].ravel()
    sy = f['sy'].ravel()
    pl = seq >= plastic_frac * sy
    out = {}
    for mat, m in (("core", ~can), ("can", can)):
        res = {}
        for tag, mm in (("plastic", sel & m & pl), ("all", sel & m)):
            if mm.sum() == 0:
                res[tag] = None
                continue
            res[tag] = dict(sigma_m=wmedian(sm[mm], w[mm]), eta=wmedian(sm[mm] / seq[mm], w[mm]),
                            s1_over_seq=wmedian(s1[mm] / seq[mm], w[mm]),
                            sigma_eq=wmedian(seq[mm], w[mm]),
                            n_points=int(mm.sum()), area=float(w[mm].sum()))
        out[mat] = res
    return out


def shear_plane_line(solver, n=400):
    """Stresses sampled on the shear-plane segment O-C itself (excluding 2 % at each end):
    length-averaged sigma_m over the whole section and per material, and the exact
    horizontal/vertical force transmitted across the plane (normalised by W)."""
    g = solver.geom
    s = solver
    pr = Probe(s)
    tt = np.linspace(0.02, 0.98, n)
    X = np.outer(g.S, tt)
    ux, uy, uxx, uxy, uyx, uyy, p = pr.fields(X)
    d11, d22, d12 = uxx, uyy, 0.5 * (uxy + uyx)
    DD = d11 ** 2 + d22 ** 2 + 2 * d12 ** 2
    e = np.sqrt(2.0 / 3.0 * DD + s.er ** 2)
    psi = pr._eval(s.b2, X, s.psi)[0] if s.psi is not None else s.V * s.W * (1 - tt)
    can = s.can_mask(psi) if s.can is not None else np.zeros(n, bool)
    # sigma_Y on the plane: core/can pp or hardening with the SUPG strain
    epsl = np.maximum(pr._eval(s.bp, X, s.eps_nodal)[0], 0.0)
    sy = np.where(can, s.can.sy(epsl) if s.can is not None else 0.0, s.core.sy(epsl))
    mu = sy / (3 * e)
    sxx, syy, sxy = -p + 2 * mu * d11, -p + 2 * mu * d22, 2 * mu * d12
    L = np.linalg.norm(g.S)
    nrm = np.array([g.S[1], -g.S[0]]) / L  # normal of O-C pointing to the exit side
    if nrm @ g.e < 0:
        nrm = -nrm
    tx = sxx * nrm[0] + sxy * nrm[1]
    ty = sxy * nrm[0] + syy * nrm[1]
    out = dict(sigma_m_line_mean=float(np.mean(-p)),
               force_x_over_W=float(np.mean(tx) * L / g.W),
               force_y_over_W=float(np.mean(ty) * L / g.W),
               sigma_n_line_mean=float(np.mean(tx * nrm[0] + ty * nrm[1])))
    for mat, m in (("core", ~can), ("can", can)):
        out[mat] = None if m.sum() == 0 else dict(sigma_m_mean=float(np.mean(-p[m])),
                                                 sigma_m_median=float(np.median(-p[m])),
                                                 length_fraction=float(m.mean()))
    return out
