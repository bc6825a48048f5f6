"""Steady rigid-(visco)plastic flow formulation (Taylor-Hood P2/P1) for the ECAP die.

Unknowns: velocity u (P2), pressure p (P1), sigma = -p I + 2 mu D,
mu = sigma_Y / (3 e),  e = sqrt(2/3 D:D + er^2)   (plane strain, D_zz = 0).

The velocity field minimises  Pi(u) = int sigma_Y e dA  subject to div u = 0 and
the boundary conditions (convex for a frozen sigma_Y field).  We use Newton's method
on the saddle-point system with a backtracking line search on Pi, with continuation
in er.  Outer (fixed-point) iterations update the material map (stream function psi)
and the accumulated strain field (steady SUPG transport u.grad(eps) = e_eq).
"""
import time
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from skfem import (Basis, FacetBasis, ElementTriP1, ElementTriP2, ElementVector,
                   BilinearForm, LinearForm, asm)
from skfem.helpers import sym_grad, ddot, div


# ----------------------------------------------------------------------------- forms
@BilinearForm
def _a_tangent(u, v, w):
    Du = sym_grad(u)
    Dv = sym_grad(v)
    DuD = w['d11'] * Du[0, 0] + 2.0 * w['d12'] * Du[0, 1] + w['d22'] * Du[1, 1]
    DvD = w['d11'] * Dv[0, 0] + 2.0 * w['d12'] * Dv[0, 1] + w['d22'] * Dv[1, 1]
    return 2.0 * w['mu'] * (ddot(Du, Dv) - w['beta'] * (2.0 / 3.0) * DuD * DvD / w['e2'])


@BilinearForm
def _fric_tangent(u, v, w):
    t0, t1 = -w.n[1], w.n[0]
    ut = u[0] * t0 + u[1] * t1
    vt = v[0] * t0 + v[1] * t1
    return w['mk'] * w['vr2'] / (w['vt'] ** 2 + w['vr2']) ** 1.5 * ut * vt


@LinearForm
def _fric_force(v, w):
    t0, t1 = -w.n[1], w.n[0]
    vt = v[0] * t0 + v[1] * t1
    return w['mk'] * w['vt'] / np.sqrt(w['vt'] ** 2 + w['vr2']) * vt


@BilinearForm
def _a_secant(u, v, w):
    return 2.0 * w['mu'] * ddot(sym_grad(u), sym_grad(v))


@BilinearForm
def _b_div(u, q, w):
    return div(u) * q


@BilinearForm
def _lap(u, v, w):
    return u.grad[0] * v.grad[0] + u.grad[1] * v.grad[1]


@LinearForm
def _psi_rhs(v, w):
    # grad psi = (-u_y, u_x)
    return -w['uy'] * v.grad[0] + w['ux'] * v.grad[1]


@BilinearForm
def _supg_lhs(e, v, w):
    ue = w['ux'] * e.grad[0] + w['uy'] * e.grad[1]
    uv = w['ux'] * v.grad[0] + w['uy'] * v.grad[1]
    return ue * (v + w['tau'] * uv)


@LinearForm
def _supg_rhs(v, w):
    uv = w['ux'] * v.grad[0] + w['uy'] * v.grad[1]
    return w['src'] * (v + w['tau'] * uv)


class Material:
    """sigma_Y = A + B eps^n  (B = 0 or hardening=False -> constant)."""

    def __init__(self, name, A, B=0.0, n=1.0, pp_strain=None, hardening=True):
        self.name = name
        self.A, self.B, self.n = float(A), float(B), float(n)
        self.hardening = hardening and self.B != 0.0
        self.pp = float(A) if pp_strain is None else self.A + self.B * pp_strain ** self.n

    def sy(self, eps):
        if self.hardening:
            return self.A + self.B * np.maximum(eps, 0.0) ** self.n
        return np.full_like(np.asarray(eps, dtype=float), self.pp)

    def to_dict(self):
        return dict(name=self.name, A=self.A, B=self.B, n=self.n, hardening=self.hardening,
                    sigma_Y_pp=self.pp)


class ECAPSolver:
    def __init__(self, mesh, geom, core, can=None, can_thickness=0.0, V=1.0,
                 er_rel=1e-2, intorder=4, verbose=True, friction_m=0.0, vr_rel=1e-3):
        """friction_m: Tresca friction factor m on all die walls (tau = m k of the
        material at the wall, k = sigma_Y/sqrt(3)), regularised as
        m k v_t/sqrt(v_t^2 + v_r^2), v_r = vr_rel V.  0 = frictionless (default)."""
        self.friction_m = float(friction_m)
        self.vr = vr_rel * V
        self.mesh = mesh
        self.geom = geom
        self.core = core
        self.can = can
        self.t = float(can_thickness) if can is not None else 0.0
        self.V = float(V)
        self.W = geom.W
        self.er_target = er_rel * self.V / self.W
        self.verbose = verbose
        self.newton_beta = 1.0
        self.relax = 0.5      # under-relaxation of the material map psi
        self.relax_eps = 0.5  # strain field (hardening), same under-relaxation
        self.bv = Basis(mesh, ElementVector(ElementTriP2()), intorder=intorder)
        self.bp = self.bv.with_element(ElementTriP1())
        self.b2 = self.bv.with_element(ElementTriP2())
        self.ix, self.iy = self.bv.split_indices()
        self._setup_bc()
        self._setup_friction(intorder)
        self.B = asm(_b_div, self.bv, self.bp).tocsr()
        self.Lap2 = asm(_lap, self.b2).tocsr()
        self.Lap1 = None
        nel, nqp = self.bv.dx.shape
        self.eps_qp = np.zeros((nel, nqp))
        self.psi = None
        self.eps_nodal = np.zeros(self.bp.N)
        self.log = []

    # ------------------------------------------------------------------ boundary
    def _classify(self, X):
        """For points X (2,N): list of (kind, normal) segments containing each point."""
        tol = 1e-7 * self.W
        res = [[] for _ in range(X.shape[1])]
        for name, kind, p0, p1, nrm in self.geom.segments:
            d = p1 - p0
            Ld = np.linalg.norm(d)
            tvec = d / Ld
            rel = X - p0[:, None]
            s = tvec @ rel
            dist = np.abs(-tvec[1] * rel[0] + tvec[0] * rel[1])
            on = (dist < tol) & (s > -tol) & (s < Ld + tol)
            for i in np.nonzero(on)[0]:
                res[i].append((name, kind, nrm))
        on, nr = self.geom.on_arc(X, tol)
        for i in np.nonzero(on)[0]:
            res[i].append(("outer_arc", "wall", nr[:, i]))
        return res

    def _setup_bc(self):
        b2 = self.b2
        bf = self.mesh.boundary_facets()
        bdofs = np.unique(b2.get_dofs(bf).flatten())
        X = b2.doflocs[:, bdofs]
        segs = self._classify(X)
        N2 = b2.N
        ix, iy = self.ix, self.iy
        uD = np.zeros(self.bv.N)
        fixed = np.zeros(self.bv.N, dtype=bool)
        slip_nodes, slip_t = [], []
        inlet_nodes = []
        self.wall_nodes = []
        for k, node in enumerate(bdofs):
            s = segs[k]
            kinds = [q[1] for q in s]
            if 'inlet' in kinds:
                fixed[ix[node]] = fixed[iy[node]] = True
                uD[iy[node]] = -self.V
                inlet_nodes.append(node)
                continue
            walls = [q[2] for q in s if q[1] == 'wall']
            if len(walls) == 0:
                continue
            nrms = np.array(walls)
            if len(walls) > 1 and abs(nrms[0][0] * nrms[1][1] - nrms[0][1] * nrms[1][0]) > 1e-6:
                fixed[ix[node]] = fixed[iy[node]] = True
                continue
            nrm = nrms[0]
            slip_nodes.append(node)
            slip_t.append(np.array([-nrm[1], nrm[0]]))
        self.inlet_nodes = np.array(inlet_nodes)
        # transformation u = T a + uD
        rows, cols, vals = [], [], []
        col = 0
        slip_set = set(slip_nodes)
        tmap = dict(zip(slip_nodes, slip_t))
        for node in range(N2):
            if fixed[ix[node]]:
                continue
            if node in slip_set:
                tv = tmap[node]
                rows += [ix[node], iy[node]]
                cols += [col, col]
                vals += [tv[0], tv[1]]
                col += 1
            else:
                rows += [ix[node], iy[node]]
                cols += [col, col + 1]
                vals += [1.0, 1.0]
                col += 2
        self.T = sp.csr_matrix((vals, (rows, cols)), shape=(self.bv.N, col))
        self.uD = uD
        self.fixed = fixed
        self.nred = col
        # inlet reaction test vector: y-dofs of inlet nodes
        self.inlet_y = iy[self.inlet_nodes]
        # psi Dirichlet data on walls+inlet (P2 scalar)
        psiD = np.full(N2, np.nan)
        for k, node in enumerate(bdofs):
            for name, kind, nrm in segs[k]:
                x = X[0, k]
                if name == 'inlet':
                    psiD[node] = self.V * (x + self.W)
                elif name in ('entry_outer', 'exit_outer', 'outer_arc'):
                    psiD[node] = 0.0
                elif name in ('entry_inner', 'exit_inner'):
                    psiD[node] = self.V * self.W
        self.psiD = psiD
        # inlet nodes of the P1 basis (strain transport)
        bf_in = []
        self._p1_inlet = np.array([i for i in range(self.mesh.p.shape[1])
                                   if abs(self.mesh.p[1, i] - self.geom.y_in) < 1e-7 * self.W])

    def _setup_friction(self, intorder):
        self.fb = None
        if self.friction_m <= 0:
            return
        bf = self.mesh.boundary_facets()
        mid = self.mesh.p[:, self.mesh.facets[:, bf]].mean(axis=1)
        segs = self._classify(mid)
        wall = np.array([any(q[1] == 'wall' for q in sg) for sg in segs])
        outer = np.array([any(q[0] in ('entry_outer', 'exit_outer', 'outer_arc') for q in sg)
                          for sg in segs])
        self.fric_facets = bf[wall]
        self.fb = FacetBasis(self.mesh, ElementVector(ElementTriP2()), facets=self.fric_facets,
                             intorder=intorder)
        self.fb1 = self.fb.with_element(ElementTriP1())
        self.fric_outer = outer[wall]

    def _fric_mk(self):
        """m k at the wall facet quadrature points (wall material = outer/inner layer)."""
        eps = np.maximum(self.fb1.interpolate(self.eps_nodal).value, 0.0)
        mat = self.can if (self.can is not None and self.t > 0) else self.core
        return self.friction_m * mat.sy(eps) / np.sqrt(3.0)

    def _fric_vt(self, u):
        val = self.fb.interpolate(u).value
        n = self.fb.normals
        return val[0] * (-n[1]) + val[1] * n[0]

    def friction_terms(self, u, want_K=False):
        if self.fb is None:
            return 0.0, 0.0, None
        mk = self._fric_mk()
        vt = self._fric_vt(u)
        vr2 = self.vr ** 2
        Pi = np.sum(mk * np.sqrt(vt ** 2 + vr2) * self.fb.dx)
        F = asm(_fric_force, self.fb, mk=mk, vt=vt, vr2=vr2)
        K = asm(_fric_tangent, self.fb, mk=mk, vt=vt, vr2=vr2) if want_K else None
        return Pi, F, K

    # ------------------------------------------------------------------ kinematics
    def rates(self, u):
        g = self.bv.interpolate(u).grad
        d11 = g[0, 0]
        d22 = g[1, 1]
        d12 = 0.5 * (g[0, 1] + g[1, 0])
        DD = d11 ** 2 + d22 ** 2 + 2 * d12 ** 2
        return d11, d12, d22, DD

    # ------------------------------------------------------------------ materials
    def sigma_y_qp(self):
        """sigma_Y at quadrature points from psi (material) and eps (hardening)."""
        sy = self.core.sy(self.eps_qp)
        if self.can is not None and self.psi is not None and self.t > 0:
            psi = self.b2.interpolate(self.psi).value
            m = self.can_mask(psi)
            sy = np.where(m, self.can.sy(self.eps_qp), sy)
        return sy

    def can_mask(self, psi):
        if self.can is None or self.t <= 0:
            return np.zeros_like(psi, dtype=bool)
        return (psi < self.t * self.V) | (psi > (self.W - self.t) * self.V)

    def initial_psi(self):
        """Before any flow: psi from the entry-channel kinematics, mapped per block."""
        X = self.b2.doflocs
        g = self.geom
        ex = g.in_exit_side(X)
        psi = self.V * (X[0] + self.W)
        s, q = g.exit_coords(X)
        psi[ex] = self.V * (self.W - q[ex])
        return np.clip(psi, 0, self.V * self.W)

    def update_psi(self, u):
        ux = self.b2.interpolate(u[self.ix]).value
        uy = self.b2.interpolate(u[self.iy]).value
        f = asm(_psi_rhs, self.b2, ux=ux, uy=uy)
        D = np.nonzero(~np.isnan(self.psiD))[0]
        I = np.setdiff1d(np.arange(self.b2.N), D)
        x = np.zeros(self.b2.N)
        x[D] = self.psiD[D]
        A = self.Lap2
        rhs = f[I] - A[I][:, D] @ x[D]
        x[I] = spla.spsolve(A[I][:, I].tocsc(), rhs)
        return x

    def update_strain(self, u):
        """Steady SUPG transport u.grad(eps) = e_eq, eps = 0 at the inlet (P1)."""
        d11, d12, d22, DD = self.rates(u)
        src = np.sqrt(2.0 / 3.0 * DD)
        ux = self.b2.interpolate(u[self.ix]).value
        uy = self.b2.interpolate(u[self.iy]).value
        speed = np.sqrt(ux ** 2 + uy ** 2)
        hK = np.sqrt(2.0 * np.abs(self.bv.mapping.detDF(np.zeros((2, 1)))))  # (nel,1)
        hK = np.broadcast_to(hK.reshape(-1, 1), speed.shape)
        tau = hK / (2.0 * np.maximum(speed, 1e-3 * self.V))
        A = asm(_supg_lhs, self.bp, ux=ux, uy=uy, tau=tau).tocsr()
        f = asm(_supg_rhs, self.bp, ux=ux, uy=uy, tau=tau, src=src)
        D = self._p1_inlet
        I = np.setdiff1d(np.arange(self.bp.N), D)
        x = np.zeros(self.bp.N)
        x[I] = spla.spsolve(A[I][:, I].tocsc(), f[I])
        self.eps_nodal = x
        self.eps_qp = np.maximum(self.bp.interpolate(x).value, 0.0)
        return x

    # ------------------------------------------------------------------ flow solve
    def _assemble(self, u, sy, er, beta):
        d11, d12, d22, DD = self.rates(u)
        e2 = 2.0 / 3.0 * DD + er ** 2
        e = np.sqrt(e2)
        mu = sy / (3.0 * e)
        K = asm(_a_tangent, self.bv, mu=mu, d11=d11, d12=d12, d22=d22, e2=e2, beta=beta)
        if self.fb is not None:
            K = K + self.friction_terms(u, want_K=True)[2]
        return K, mu

    def dissipation(self, u, sy, er):
        d11, d12, d22, DD = self.rates(u)
        e = np.sqrt(2.0 / 3.0 * DD + er ** 2)
        return np.sum(sy * e * self.bv.dx) + (self.friction_terms(u)[0] if self.fb is not None else 0.0)

    def power(self, u, sy, er):
        """Plastic power int sigma':D dA (equals punch force x V for frictionless walls)."""
        d11, d12, d22, DD = self.rates(u)
        e = np.sqrt(2.0 / 3.0 * DD + er ** 2)
        Pf = 0.0
        if self.fb is not None:
            vt = self._fric_vt(u)
            Pf = np.sum(self._fric_mk() * vt ** 2 / np.sqrt(vt ** 2 + self.vr ** 2) * self.fb.dx)
        return np.sum(sy * (2.0 / 3.0) * DD / e * self.bv.dx) + Pf

    def internal_force(self, u, sy, er):
        d11, d12, d22, DD = self.rates(u)
        e = np.sqrt(2.0 / 3.0 * DD + er ** 2)
        A = asm(_a_secant, self.bv, mu=sy / (3.0 * e))
        F = A @ u
        if self.fb is not None:
            F = F + self.friction_terms(u)[1]
        return F

    def _saddle_solve(self, K, rhs_u, rhs_p):
        T = self.T
        Kr = (T.T @ K @ T).tocsr()
        Br = (self.B @ T).tocsr()
        M = sp.bmat([[Kr, -Br.T], [-Br, None]], format='csc')
        sol = spla.spsolve(M, np.concatenate([rhs_u, rhs_p]))
        return sol[:self.nred], sol[self.nred:]

    def stokes_init(self, sy):
        mu = sy / (3.0 * self.V / self.W)
        K = asm(_a_secant, self.bv, mu=mu)
        a, p = self._saddle_solve(K, -self.T.T @ (K @ self.uD), self.B @ self.uD)
        return self.T @ a + self.uD, p

    def _direction(self, u, sy, er, beta):
        K, mu = self._assemble(u, sy, er, beta=beta)
        F = self.internal_force(u, sy, er)
        try:
            a, pn = self._saddle_solve(K, -self.T.T @ F, self.B @ u)
        except RuntimeError:
            return None, None, F
        du = self.T @ a
        if not (np.all(np.isfinite(du)) and np.all(np.isfinite(pn))):
            return None, None, F
        return du, pn, F

    def _safe_pi(self, u, sy, er):
        with np.errstate(all='ignore'):
            v = self.dissipation(u, sy, er)
        return v if np.isfinite(v) else 1e300

    def _line_search(self, u, du, F, sy, er):
        """Full step if it decreases Pi (or changes it only at round-off level), else an
        exact line search on the convex function Pi(u + alpha du), alpha in [0, 1]."""
        from scipy.optimize import minimize_scalar
        Pi0 = self._safe_pi(u, sy, er)
        Pi1 = self._safe_pi(u + du, sy, er)
        slope = F @ du
        if Pi1 <= Pi0 + 1e-4 * slope or (Pi1 - Pi0) <= 1e-12 * abs(Pi0):
            return 1.0, Pi1, Pi0
        r = minimize_scalar(lambda a: self._safe_pi(u + a * du, sy, er),
                            bounds=(0.0, 1.0), method='bounded', options=dict(xatol=1e-3))
        return float(r.x), float(r.fun), Pi0

    def newton(self, u, p, sy, er, tol=1e-5, maxit=40):
        """Damped Newton (tangent with beta = newton_beta); falls back to a Picard
        (secant, beta = 0) direction if the Newton system is singular or its step does
        not decrease Pi.  Converged when ||du||_2/||u||_2 < tol."""
        it = 0
        hist = []
        self.newton_last = dict(full_step=np.inf, l2_step=np.inf, alpha=0.0, its=0, picard=0)
        npic = 0
        for it in range(1, maxit + 1):
            du, pn, F = self._direction(u, sy, er, self.newton_beta)
            alpha = 0.0
            if du is not None:
                alpha, Pi1, Pi0 = self._line_search(u, du, F, sy, er)
            l2_full = np.linalg.norm(du) / max(np.linalg.norm(u), 1e-300) if du is not None else np.inf
            if (du is None or (Pi1 >= Pi0 and alpha < 1e-3)) and l2_full > tol:
                npic += 1
                du, pn, F = self._direction(u, sy, er, 0.0)
                if du is None:
                    break
                alpha, Pi1, Pi0 = self._line_search(u, du, F, sy, er)
            u = u + alpha * du
            p = pn
            full = np.abs(du).max() / self.V
            l2 = np.linalg.norm(du) / max(np.linalg.norm(u), 1e-300)
            hist.append((it, alpha, alpha * full))
            self.newton_last = dict(full_step=float(full), l2_step=float(l2), alpha=float(alpha),
                                    its=it, picard=npic)
            # converged: relative L2 Newton step below tol (the max-norm step has a
            # round-off floor ~1e-6 V set by the sparse direct solver near the corners)
            if l2 < tol:
                self.newton_last['converged'] = True
                break
        else:
            self.newton_last['converged'] = False
        self.newton_last.setdefault('converged', False)
        return u, p, it, hist

    def residual(self, u, p, sy, er):
        F = self.internal_force(u, sy, er)
        r = F - self.B.T @ p
        free = np.linalg.norm(self.T.T @ r)
        react = np.linalg.norm(r[self.fixed])
        return free / max(react, 1e-300), r

    def solve(self, max_outer=15, tol_outer=1e-3, er_stages=(1.0, 1e-1), newton_tol=1e-5,
              newton_maxit=100):
        t0 = time.time()
        self.psi = self.initial_psi() if self.can is not None else None
        sy = self.sigma_y_qp()
        u, p = self.stokes_init(sy)
        W, V = self.W, self.V
        newton_its = 0
        # continuation in er
        for er_rel in er_stages:
            er = max(er_rel * V / W, self.er_target)
            u, p, it, _ = self.newton(u, p, sy, er, tol=1e-4)
            newton_its += it
        er = self.er_target
        hist = []
        converged = False
        pp_old = None
        needs_outer = (self.can is not None) or self.core.hardening
        # intermediate outer iterations use a looser Newton tolerance; the final flow
        # solve (below) is always done to newton_tol
        tol_it = 1e-4 if needs_outer else newton_tol
        for outer in range(1, max_outer + 1):
            u, p, it, nh = self.newton(u, p, sy, er, tol=tol_it, maxit=newton_maxit)
            newton_its += it
            newton_conv = self.newton_last['converged']
            pp = self.punch_pressure(u, p, sy, er)
            # fixed-point update of material map and strain field, under-relaxed
            # (omega = 0.5 from the 2nd update) to damp the 2-cycle caused by the
            # sharp psi threshold at quadrature points
            om = 1.0 if outer == 1 else self.relax
            if self.can is not None:
                self.psi = (1 - om) * self.psi + om * self.update_psi(u)
            eps_old = self.eps_qp.copy()
            self.update_strain(u)
            oe = 1.0 if outer == 1 else self.relax_eps
            self.eps_qp = (1 - oe) * eps_old + oe * self.eps_qp
            sy_new = self.sigma_y_qp()
            dsy = np.sum(np.abs(sy_new - sy) * self.bv.dx) / np.sum(sy * self.bv.dx)
            dpp = abs(pp - pp_old) / abs(pp) if pp_old is not None else np.inf
            hist.append(dict(outer=outer, newton_its=it, newton_converged=newton_conv,
                             newton_last_step=self.newton_last['l2_step'],
                             punch_pressure=pp, dsy_rel_L1=dsy,
                             dpp_rel=dpp))
            if self.verbose:
                print(f"  outer {outer}: newton {it}, p_punch {pp/1e6:.3f} MPa, "
                      f"d(sy) {dsy:.2e}, d(pp) {dpp:.2e}", flush=True)
            if not needs_outer:
                converged = True
                sy_solved = sy
                break
            sy_solved = sy
            if dsy < tol_outer and dpp < tol_outer:
                converged = True
                break
            sy = sy_new
            pp_old = pp
        if needs_outer:
            # final tight flow solve: with the converged sigma_Y field, or (not converged)
            # with the latest material/strain field
            sy_final = sy_solved if converged else sy
            u, p, it, nh = self.newton(u, p, sy_final, er, tol=newton_tol, maxit=newton_maxit)
            newton_its += it
            newton_conv = self.newton_last['converged']
            sy_solved = sy_final
        sy = sy_solved  # the sigma_Y field the final velocity field was solved with
        res, r = self.residual(u, p, sy, er)
        self.u, self.p, self.sy = u, p, sy
        self.er = er
        self.info = dict(newton_iterations=newton_its, outer_iterations=outer,
                         outer_converged=converged, residual_rel=float(res),
                         newton_converged=bool(newton_conv),
                         newton_last_step=self.newton_last['l2_step'],
                         er=float(er), er_rel=float(er * W / V), outer_history=hist,
                         solve_time_s=time.time() - t0)
        return self.info

    # ------------------------------------------------------------------ outputs
    def punch_pressure(self, u, p, sy, er):
        F = self.internal_force(u, sy, er)
        r = F - self.B.T @ p
        fy = r[self.inlet_y].sum()  # = int_inlet sigma_yy dx
        return -fy / self.W

    def qp_fields(self):
        """Stress quantities at quadrature points."""
        u, p, sy, er = self.u, self.p, self.sy, self.er
        d11, d12, d22, DD = self.rates(u)
        e = np.sqrt(2.0 / 3.0 * DD + er ** 2)
        mu = sy / (3.0 * e)
        s11, s12, s22 = 2 * mu * d11, 2 * mu * d12, 2 * mu * d22
        P = self.bp.interpolate(p).value
        seq = np.sqrt(1.5 * (s11 ** 2 + s22 ** 2 + 2 * s12 ** 2))
        R = np.sqrt((0.5 * (s11 - s22)) ** 2 + s12 ** 2)
        s1_in = -P + 0.5 * (s11 + s22) + R
        s1 = np.maximum(s1_in, -P)
        X = self.bv.mapping.F(self.bv.quadrature[0])  # (2, nel, nqp)
        out = dict(x=X[0], y=X[1], sm=-P, seq=seq, s1=s1, sy=sy, eeq=np.sqrt(2.0 / 3.0 * DD),
                   w=self.bv.dx, eps=self.eps_qp)
        if self.psi is not None:
            out['psi'] = self.b2.interpolate(self.psi).value
        else:
            out['psi'] = None
        return out
