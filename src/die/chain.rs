//! The wall [`Chain`]: one connected wall surface of primitives, with its normals, its
//! offset curves (the particle layers) and their sampling into wall particles.

use super::WallParticle;
use super::geometry::*;
use glam::DVec2;

/// A connected wall curve. `side` = +1 when the material is on the right of the direction
/// of travel, −1 when on the left; normals (into the material) are `side`·right normal.
#[derive(Clone, Debug)]
pub(super) struct Chain {
    pub(super) prims: Vec<Prim>,
    pub(super) side: f64,
}

impl Chain {
    pub(super) fn new(prims: Vec<Prim>, side: f64) -> Self {
        Self { prims, side }
    }

    pub(super) fn len(&self) -> usize {
        self.prims.len()
    }

    pub(super) fn normal(&self, tangent: DVec2) -> DVec2 {
        right_normal(tangent) * self.side
    }

    pub(super) fn normal_start(&self, i: usize) -> DVec2 {
        self.normal(self.prims[i].tangent_start())
    }

    pub(super) fn normal_end(&self, i: usize) -> DVec2 {
        self.normal(self.prims[i].tangent_end())
    }

    /// The curve at distance `d` on the steel side.
    pub(super) fn offset(&self, d: f64) -> Chain {
        if d <= 0.0 {
            return self.clone();
        }
        let kept: Vec<(usize, Prim)> = self
            .prims
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.offset(self.side, d).map(|q| (i, q)))
            .collect();
        // Offset primitives with the original direction of travel of each (segments keep it;
        // a trimmed segment whose end passes its start is swallowed by its neighbours).
        let mut out: Vec<(Prim, DVec2)> = Vec::with_capacity(kept.len() + 4);
        let mut prev_orig: Option<usize> = None;
        for (i, mut p) in kept {
            let dir_p = self.prims[i].tangent_start();
            if let Some(j) = prev_orig {
                let t1 = self.prims[j].tangent_end();
                let t2 = dir_p;
                let turn = signed_angle(t1, t2);
                let adjacent = i == j + 1;
                if adjacent && turn.abs() <= TANGENT_EPS_RAD {
                    // Tangent-continuous: the offsets meet.
                } else if adjacent && turn * -self.side > 0.0 {
                    // Turning toward the material: the steel side is convex, round join.
                    let v = self.prims[j].end();
                    let n1 = self.normal(t1);
                    let n2 = self.normal(t2);
                    let join = Prim::Arc {
                        c: v,
                        r: d,
                        a0: angle_of(-n1),
                        sweep: signed_angle(n1, n2),
                    };
                    out.push((join, join.tangent_end()));
                } else {
                    // Steel side concave (or a vanished arc in between): trim to the
                    // intersection of the offset lines; the steel is locally convex there, so
                    // its erosion is the intersection of the offset half-planes.
                    while let (Some(&(last, u1)), Prim::Seg { a: a2, b: b2 }) = (out.last(), p) {
                        let k = out.len();
                        match last {
                            Prim::Seg { a: a1, .. } => {
                                let den = u1.perp_dot(t2);
                                if den.abs() <= 1e-15 {
                                    break;
                                }
                                let x = a1 + u1 * ((a2 - a1).perp_dot(t2) / den);
                                if (x - a1).dot(u1) <= 0.0 && k >= 2 {
                                    out.pop();
                                    continue;
                                }
                                out[k - 1].0 = Prim::Seg { a: a1, b: x };
                                p = Prim::Seg { a: x, b: b2 };
                            }
                            Prim::Arc { c, r, a0, sweep } => {
                                if let Some((u, x)) = arc_line_hit(c, r, a0, sweep, a2, t2) {
                                    out[k - 1].0 = Prim::Arc {
                                        c,
                                        r,
                                        a0,
                                        sweep: sweep.signum() * u,
                                    };
                                    p = Prim::Seg { a: x, b: b2 };
                                } else if k >= 2 {
                                    // The arc lies wholly in the swallowed part.
                                    out.pop();
                                    continue;
                                }
                            }
                        }
                        break;
                    }
                }
            }
            out.push((p, dir_p));
            prev_orig = Some(i);
        }
        let out: Vec<Prim> = out
            .into_iter()
            .filter(|(p, u)| match *p {
                Prim::Seg { a, b } => (b - a).dot(*u) > 1e-13,
                Prim::Arc { .. } => p.length() > 1e-13,
            })
            .map(|(p, _)| p)
            .collect();
        // Bridge any remaining gaps (not expected for valid dies).
        let mut bridged: Vec<Prim> = Vec::with_capacity(out.len());
        for p in out {
            if let Some(last) = bridged.last() {
                let (e, s) = (last.end(), p.start());
                if e.distance(s) > 1e-12 {
                    bridged.push(Prim::Seg { a: e, b: s });
                }
            }
            bridged.push(p);
        }
        Chain::new(bridged, self.side)
    }

    /// Position and unit normal at arc length `s` from the chain start; at joints the normals
    /// of both sides are averaged.
    pub(super) fn eval(&self, s: f64, cum: &[f64]) -> (DVec2, DVec2) {
        let n = self.len();
        let eps = 1e-9 * cum[n].max(1e-300);
        let k = (0..n).find(|&k| s <= cum[k + 1]).unwrap_or(n - 1);
        let local = (s - cum[k]).clamp(0.0, self.prims[k].length());
        let pos = self.prims[k].point(local);
        let mut normal = self.normal(self.prims[k].tangent(local));
        if local <= eps && k > 0 {
            normal += self.normal_end(k - 1);
        } else if local >= self.prims[k].length() - eps && k + 1 < n {
            normal += self.normal_start(k + 1);
        }
        (pos, normal.normalize())
    }

    /// Appends particles at spacing ≤ `dx` along the chain; sharp corners (turn > 61°) get a
    /// particle on the corner point.
    pub(super) fn sample(&self, dx: f64, layer: u32, out: &mut Vec<WallParticle>) {
        let n = self.len();
        if n == 0 {
            return;
        }
        let mut cum = vec![0.0; n + 1];
        for k in 0..n {
            cum[k + 1] = cum[k] + self.prims[k].length();
        }
        // Piece boundaries in arc length.
        let mut bounds = vec![0.0];
        for k in 0..n - 1 {
            let turn = signed_angle(
                self.prims[k].tangent_end(),
                self.prims[k + 1].tangent_start(),
            );
            if turn.abs() > ANCHOR_TURN_RAD {
                bounds.push(cum[k + 1]);
            }
        }
        bounds.push(cum[n]);
        for (pi, w) in bounds.windows(2).enumerate() {
            let len = w[1] - w[0];
            let count = ((len / dx) - 1e-9).ceil().max(1.0) as usize;
            let h = len / count as f64;
            let first = if pi == 0 { 0 } else { 1 };
            for j in first..=count {
                let s = if j == count {
                    w[1]
                } else {
                    w[0] + h * j as f64
                };
                let (position, normal) = self.eval(s, &cum);
                out.push(WallParticle {
                    position,
                    normal,
                    layer,
                });
            }
        }
    }

    /// The curve as a polyline for drawing.
    pub(super) fn polyline(&self) -> Vec<DVec2> {
        let mut pts = Vec::new();
        if let Some(first) = self.prims.first() {
            pts.push(first.start());
        }
        for p in &self.prims {
            match *p {
                Prim::Seg { b, .. } => pts.push(b),
                Prim::Arc { sweep, .. } => {
                    let k = (sweep.abs() / DRAW_ARC_STEP_RAD).ceil().max(1.0) as usize;
                    let len = p.length();
                    for i in 1..=k {
                        pts.push(p.point(len * i as f64 / k as f64));
                    }
                }
            }
        }
        pts
    }
}
