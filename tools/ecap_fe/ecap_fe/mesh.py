"""Geometry and structured triangulation of the 2D plane-strain ECAP die.

Entry channel: x in [-W, 0], y in [0, y_in], material moves -y.
Inner corner at the origin O.  Exit direction e = (cos b, -sin b), b = phi - 90 deg,
cross-channel unit normal n = (-sin b, -cos b) pointing from the inner exit wall
to the outer exit wall.  Outer (sharp) corner C = (-W, -W tan((180 - phi)/2)).
The shear plane is the segment O-C.

Mesh: three structured blocks sharing the same n_cross nodes across the channel:
  * entry block (rectangle),
  * corner fan: rays from O to points P_i on the outer path (-W,0) -> C -> W n,
    graded toward C so that the shear plane O-C is a mesh line with fine rays
    on either side,
  * exit block (parallelogram/rectangle along e).
Nodes are merged by coordinates; degenerate triangles at O are dropped.
"""
import numpy as np
from skfem import MeshTri


def graded(L, h0, h1, r=1.12):
    """Breakpoints 0..L, first spacing ~h0, growing geometrically by r to at most h1."""
    s = [0.0]
    h = h0
    while s[-1] < L - 1e-12 * L:
        s.append(s[-1] + h)
        h = min(h * r, h1)
    s = np.array(s)
    if len(s) > 2 and (s[-1] - L) > 0.5 * (s[-1] - s[-2]):
        s = s[:-1]
    return s * (L / s[-1])


class Geometry:
    def __init__(self, W=0.010, phi_deg=90.0, y_in=None, L_out=None, psi_deg=0.0):
        self.W = float(W)
        self.phi = float(phi_deg)
        self.y_in = 1.5 * W if y_in is None else float(y_in)
        self.L_out = 2.5 * W if L_out is None else float(L_out)
        b = np.radians(self.phi - 90.0)
        self.e = np.array([np.cos(b), -np.sin(b)])
        self.n = np.array([-np.sin(b), -np.cos(b)])
        self.C = np.array([-W, -W * np.tan(np.radians((180.0 - self.phi) / 2.0))])
        W = self.W
        L = self.L_out
        e, n = self.e, self.n
        O = np.zeros(2)
        # outer-corner arc (Iwahashi's Psi): circular arc tangent to both outer walls,
        # its end points a (entry wall) and b (exit wall) subtend the angle Psi at O.
        self.psi = float(psi_deg)
        self.arc = None
        self.a = self.b = self.C
        self.S = self.C  # end of the 'shear plane' segment O-S
        if self.psi > 0:
            def angle_for(d):
                a = self.C + d * np.array([0.0, 1.0])
                b = self.C + d * e
                c = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
                return np.degrees(np.arccos(np.clip(c, -1, 1)))
            dmax = abs(self.C[1])
            if angle_for(dmax) < self.psi - 1e-9:
                raise ValueError(f"Psi={self.psi} too large for Phi={self.phi} "
                                 f"(max {angle_for(dmax):.2f})")
            lo, hi = 0.0, dmax
            for _ in range(100):
                mid = 0.5 * (lo + hi)
                if angle_for(mid) < self.psi:
                    lo = mid
                else:
                    hi = mid
            d = 0.5 * (lo + hi)
            half = np.radians(self.phi) / 2.0
            r = d * np.tan(half)
            self.a = self.C + d * np.array([0.0, 1.0])
            self.b = self.C + d * e
            Q = self.a + r * np.array([1.0, 0.0])
            self.arc = dict(center=Q, radius=r, d=d)
            u = -self.C + Q  # direction C -> Q (towards O along the symmetry line)
            self.S = Q - r * u / np.linalg.norm(u)
        # (name, kind, p0, p1, outward normal)
        self.segments = [
            ("inlet", "inlet", np.array([-W, self.y_in]), np.array([0.0, self.y_in]), np.array([0.0, 1.0])),
            ("entry_inner", "wall", O, np.array([0.0, self.y_in]), np.array([1.0, 0.0])),
            ("entry_outer", "wall", self.a, np.array([-W, self.y_in]), np.array([-1.0, 0.0])),
            ("exit_inner", "wall", O, L * e, -n),
            ("exit_outer", "wall", self.b, W * n + L * e, n),
            ("outlet", "outlet", L * e, W * n + L * e, e),
        ]

    def on_arc(self, X, tol):
        """Mask of points on the outer arc and their outward normals."""
        if self.arc is None:
            return np.zeros(X.shape[1], bool), None
        Q, r = self.arc['center'], self.arc['radius']
        rel = X - Q[:, None]
        dist = np.linalg.norm(rel, axis=0)
        ca = self.a - Q
        cb = self.b - Q
        # between a and b: in the cone spanned by ca, cb (angle < 180)
        cr1 = ca[0] * rel[1] - ca[1] * rel[0]
        cr2 = rel[0] * cb[1] - rel[1] * cb[0]
        s1 = np.sign(ca[0] * cb[1] - ca[1] * cb[0])
        on = (np.abs(dist - r) < tol) & (s1 * cr1 >= -tol * r) & (s1 * cr2 >= -tol * r)
        return on, rel / np.maximum(dist, 1e-300)

    # channel coordinates -------------------------------------------------
    def exit_coords(self, p):
        """(s, q): distance along e from O and distance from the inner exit wall."""
        p = np.asarray(p)
        return p.T @ self.e, p.T @ self.n

    def in_exit_side(self, p):
        """True for points downstream of the shear plane O-C."""
        p = np.asarray(p)
        C = self.C
        # sign of cross product C x p : entry side is where cross > 0 for p=(-W, y>yC)
        cr = C[0] * p[1] - C[1] * p[0]
        return cr > 0

    def clip(self, p, delta):
        """Keep points inside the channel by delta (used by streamline tracing)."""
        p = np.array(p, dtype=float)
        W = self.W
        ex = self.in_exit_side(p)
        # entry side: clamp x
        ent = ~ex
        p[0, ent] = np.clip(p[0, ent], -W + delta, -delta)
        if np.any(ex):
            s, q = self.exit_coords(p[:, ex])
            q = np.clip(q, delta, W - delta)
            p[:, ex] = np.outer(self.e, s) + np.outer(self.n, q)
        if self.arc is not None:
            Q, r = self.arc['center'], self.arc['radius']
            rel = p - Q[:, None]
            dist = np.linalg.norm(rel, axis=0)
            ca, cb = self.a - Q, self.b - Q
            s1 = np.sign(ca[0] * cb[1] - ca[1] * cb[0])
            inside_cone = (s1 * (ca[0] * rel[1] - ca[1] * rel[0]) >= 0) & \
                          (s1 * (rel[0] * cb[1] - rel[1] * cb[0]) >= 0)
            out = inside_cone & (dist > r - delta)
            if np.any(out):
                p[:, out] = Q[:, None] + rel[:, out] * ((r - delta) / dist[out])
        return p

    def dist_to_shear_plane(self, p):
        p = np.asarray(p)
        C = self.S
        t = np.clip((p.T @ C) / (C @ C), 0.0, 1.0)
        proj = np.outer(C, t)
        return np.linalg.norm(p - proj, axis=0)


def _block(P, idx_offset):
    """P: (ni, nj, 2) node coordinates -> flat nodes, triangles (local indexing)."""
    ni, nj, _ = P.shape
    idx = np.arange(ni * nj).reshape(ni, nj) + idx_offset
    a = idx[:-1, :-1].ravel()
    b = idx[1:, :-1].ravel()
    c = idx[1:, 1:].ravel()
    d = idx[:-1, 1:].ravel()
    tris = np.vstack([np.stack([a, b, c]), np.stack([a, c, d])]).T if False else \
        np.concatenate([np.stack([a, b, c], axis=1), np.stack([a, c, d], axis=1)])
    return P.reshape(-1, 2), tris


def build_mesh(geom, n_cross=16, shear_factor=0.5, growth=1.12, far_factor=3.0):
    """Structured triangulation.

    n_cross      elements across the channel,
    shear_factor ray spacing at the outer corner C relative to h = W/n_cross,
    far_factor   max element length along the channels far from the corner (x h).
    """
    W = geom.W
    h = W / n_cross
    rho = np.linspace(0.0, 1.0, n_cross + 1)  # fraction from inner wall (O side)
    blocks = []
    # entry block: y from y_in (i=0) down to 0; rho from inner wall x=0 (rho=0) to x=-W
    ys = geom.y_in - graded(geom.y_in, h, far_factor * h, growth)[::-1]
    ys = geom.y_in - ys  # increasing from 0..y_in reversed below
    ys = np.sort(graded(geom.y_in, h, far_factor * h, growth))  # from y=0 upward
    Pe = np.zeros((len(ys), len(rho), 2))
    Pe[:, :, 0] = -W * rho[None, :]
    Pe[:, :, 1] = ys[:, None]
    blocks.append(Pe)
    # corner fan: outer path (-W,0) -> C -> W n
    A = np.array([-W, 0.0])
    B = W * geom.n
    a, b = geom.a, geom.b
    LA = np.linalg.norm(a - A)
    LB = np.linalg.norm(B - b)
    parts = []
    if LA > 1e-12 * W:
        sA = graded(LA, shear_factor * h, h, growth)  # measured from a
        parts.append(a[None, :] + (A - a)[None, :] * (sA[::-1] / LA)[:, None])  # A .. a
    else:
        parts.append(a[None, :])
    if geom.arc is not None:
        Q, r = geom.arc['center'], geom.arc['radius']
        t0 = np.arctan2(*(a - Q)[::-1])
        t1 = np.arctan2(*(b - Q)[::-1])
        dt = (t1 - t0 + np.pi) % (2 * np.pi) - np.pi
        nseg = max(4, int(np.ceil(abs(dt) * r / (shear_factor * h))))
        th = t0 + dt * np.linspace(0, 1, nseg + 1)[1:]
        parts.append(Q[None, :] + r * np.stack([np.cos(th), np.sin(th)], axis=1))
    if LB > 1e-12 * W:
        sB = graded(LB, shear_factor * h, h, growth)
        parts.append(b[None, :] + (B - b)[None, :] * (sB[1:] / LB)[:, None])    # after b .. B
    path = np.vstack(parts)
    Pf = rho[None, :, None] * path[:, None, :]
    blocks.append(Pf)
    # exit block
    ss = graded(geom.L_out, h, far_factor * h, growth)
    Px = ss[:, None, None] * geom.e[None, None, :] + (W * rho)[None, :, None] * geom.n[None, None, :]
    blocks.append(Px)
    nodes = []
    tris = []
    off = 0
    for P in blocks:
        p, t = _block(P, off)
        nodes.append(p)
        tris.append(t)
        off += p.shape[0]
    nodes = np.vstack(nodes)
    tris = np.vstack(tris)
    key = np.round(nodes / W, 9)
    _, uniq, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.ravel()
    nodes = nodes[uniq]
    tris = inv[tris]
    ok = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])
    tris = tris[ok]
    x = nodes[tris]
    area2 = (x[:, 1, 0] - x[:, 0, 0]) * (x[:, 2, 1] - x[:, 0, 1]) - \
            (x[:, 2, 0] - x[:, 0, 0]) * (x[:, 1, 1] - x[:, 0, 1])
    keep = np.abs(area2) > 1e-14 * W * W
    tris = tris[keep]
    area2 = area2[keep]
    neg = area2 < 0
    tris[neg] = tris[neg][:, [0, 2, 1]]
    return MeshTri(nodes.T.copy(), tris.T.copy())


def refine_corners(mesh, geom, h, levels=3, radius=2.0, corners=("O", "C")):
    """Local conforming (red-green-blue) refinement around the die corners.

    The inner corner O and the outer corner C are velocity singularities: the
    continuous FE velocity must go to zero there (both walls' slip conditions),
    which costs extra dissipation in a region ~ one element; refining it removes
    the O(h) error in the punch pressure.
    """
    pts = {"O": np.zeros(2), "C": geom.C}
    if geom.arc is not None:
        corners = tuple(c for c in corners if c != "C")  # the arc removes the outer singularity
    for k in range(levels):
        R = radius * h / 2 ** k
        c = mesh.p[:, mesh.t].mean(axis=1)
        mark = np.zeros(mesh.t.shape[1], dtype=bool)
        for name in corners:
            P = pts[name]
            dv = np.linalg.norm(mesh.p[:, mesh.t] - P[:, None, None], axis=0).min(axis=0)
            mark |= dv < R
        mesh = mesh.refined(np.nonzero(mark)[0])
    return mesh
