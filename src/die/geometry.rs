//! The wall surface's primitives (segments and circular arcs), the small vector helpers
//! they use, and the corner fillets that join straight walls.

use super::CornerArc;
use glam::DVec2;
use std::f64::consts::{PI, TAU};

/// Corners turning by more than this get a particle exactly on the corner point.
pub(super) const ANCHOR_TURN_RAD: f64 = 61.0 * PI / 180.0;
/// Below this turn angle two primitives are considered tangent-continuous.
pub(super) const TANGENT_EPS_RAD: f64 = 1e-9;
/// Angular step of the drawing polylines along arcs.
pub(super) const DRAW_ARC_STEP_RAD: f64 = 2.0 * PI / 180.0;

// ---------------------------------------------------------------------------------------
// Geometry primitives
// ---------------------------------------------------------------------------------------

/// Where on a primitive the closest point lies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Loc {
    Start,
    Interior,
    End,
}

/// A piece of wall surface, oriented in the direction of travel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Prim {
    /// Straight segment from `a` to `b`.
    Seg { a: DVec2, b: DVec2 },
    /// Circular arc: centre, radius, start angle, signed sweep (positive = counter-clockwise).
    Arc {
        c: DVec2,
        r: f64,
        a0: f64,
        sweep: f64,
    },
}

pub(super) fn right_normal(v: DVec2) -> DVec2 {
    DVec2::new(v.y, -v.x)
}

pub(super) fn rotate(v: DVec2, a: f64) -> DVec2 {
    let (s, c) = a.sin_cos();
    DVec2::new(v.x * c - v.y * s, v.x * s + v.y * c)
}

/// Rounds sines/cosines within 1e-15 of 0 or ±1 to those values (Φ = 90° gives exact axes).
pub(super) fn snap(x: f64) -> f64 {
    for v in [0.0, 1.0, -1.0] {
        if (x - v).abs() < 1e-15 {
            return v;
        }
    }
    x
}

pub(super) fn angle_of(v: DVec2) -> f64 {
    v.y.atan2(v.x)
}

pub(super) fn unit(a: f64) -> DVec2 {
    DVec2::new(a.cos(), a.sin())
}

/// Wraps an angle into (−π, π].
pub(super) fn wrap_pi(a: f64) -> f64 {
    let r = (a + PI).rem_euclid(TAU) - PI;
    if r <= -PI { r + TAU } else { r }
}

/// Signed angle from `u` to `v` (counter-clockwise positive).
pub(super) fn signed_angle(u: DVec2, v: DVec2) -> f64 {
    u.perp_dot(v).atan2(u.dot(v))
}

impl Prim {
    pub(super) fn start(&self) -> DVec2 {
        match *self {
            Prim::Seg { a, .. } => a,
            Prim::Arc { c, r, a0, .. } => c + unit(a0) * r,
        }
    }

    pub(super) fn end(&self) -> DVec2 {
        match *self {
            Prim::Seg { b, .. } => b,
            Prim::Arc { c, r, a0, sweep } => c + unit(a0 + sweep) * r,
        }
    }

    pub(super) fn length(&self) -> f64 {
        match *self {
            Prim::Seg { a, b } => a.distance(b),
            Prim::Arc { r, sweep, .. } => r * sweep.abs(),
        }
    }

    /// Point at arc length `s` from the start.
    pub(super) fn point(&self, s: f64) -> DVec2 {
        match *self {
            Prim::Seg { a, b } => {
                let len = a.distance(b);
                if len > 0.0 {
                    a + (b - a) * (s / len)
                } else {
                    a
                }
            }
            Prim::Arc { c, r, a0, sweep } => c + unit(a0 + sweep.signum() * s / r) * r,
        }
    }

    /// Unit tangent (direction of travel) at arc length `s`.
    pub(super) fn tangent(&self, s: f64) -> DVec2 {
        match *self {
            Prim::Seg { a, b } => (b - a).normalize_or_zero(),
            Prim::Arc { r, a0, sweep, .. } => arc_tangent(a0 + sweep.signum() * s / r, sweep),
        }
    }

    /// Unit tangent at a point on the primitive.
    pub(super) fn tangent_at_point(&self, q: DVec2) -> DVec2 {
        match *self {
            Prim::Seg { a, b } => (b - a).normalize_or_zero(),
            Prim::Arc { c, sweep, .. } => arc_tangent(angle_of(q - c), sweep),
        }
    }

    pub(super) fn tangent_start(&self) -> DVec2 {
        self.tangent(0.0)
    }

    pub(super) fn tangent_end(&self) -> DVec2 {
        self.tangent(self.length())
    }

    /// Closest point to `p`: distance, point, and where it lies.
    pub(super) fn closest(&self, p: DVec2) -> (f64, DVec2, Loc) {
        match *self {
            Prim::Seg { a, b } => {
                let ab = b - a;
                let l2 = ab.length_squared();
                let t = if l2 > 0.0 {
                    ((p - a).dot(ab) / l2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let q = a + ab * t;
                let loc = if t <= 0.0 {
                    Loc::Start
                } else if t >= 1.0 {
                    Loc::End
                } else {
                    Loc::Interior
                };
                (p.distance(q), q, loc)
            }
            Prim::Arc { c, r, a0, sweep } => {
                let v = p - c;
                let len = v.length();
                if len > 0.0 {
                    let ang = angle_of(v);
                    let u = if sweep >= 0.0 {
                        (ang - a0).rem_euclid(TAU)
                    } else {
                        (a0 - ang).rem_euclid(TAU)
                    };
                    if u <= sweep.abs() {
                        let q = c + v * (r / len);
                        return ((len - r).abs(), q, Loc::Interior);
                    }
                }
                let (s, e) = (self.start(), self.end());
                let (ds, de) = (p.distance(s), p.distance(e));
                if ds <= de {
                    (ds, s, Loc::Start)
                } else {
                    (de, e, Loc::End)
                }
            }
        }
    }

    /// The primitive moved by `d` toward the steel (side `side`, see [`Chain`]); `None` when
    /// an arc shrinks to nothing.
    pub(super) fn offset(&self, side: f64, d: f64) -> Option<Prim> {
        match *self {
            Prim::Seg { a, b } => {
                let n = right_normal((b - a).normalize_or_zero()) * side;
                Some(Prim::Seg {
                    a: a - n * d,
                    b: b - n * d,
                })
            }
            Prim::Arc { c, r, a0, sweep } => {
                let r2 = r - side * sweep.signum() * d;
                (r2 > 1e-12 * r.max(d)).then_some(Prim::Arc {
                    c,
                    r: r2,
                    a0,
                    sweep,
                })
            }
        }
    }

    pub(super) fn corner_arc(&self) -> CornerArc {
        match *self {
            Prim::Arc { c, r, sweep, .. } => CornerArc {
                center: c,
                radius: r,
                start: self.start(),
                end: self.end(),
                angle_deg: sweep.abs().to_degrees(),
            },
            Prim::Seg { a, b } => CornerArc {
                center: a,
                radius: 0.0,
                start: a,
                end: b,
                angle_deg: 0.0,
            },
        }
    }
}

pub(super) fn arc_tangent(angle: f64, sweep: f64) -> DVec2 {
    DVec2::new(-angle.sin(), angle.cos()) * sweep.signum()
}

/// Where the line through `a` with direction `t` crosses the arc, as (angle from the arc
/// start, point); the crossing farthest along the arc.
pub(super) fn arc_line_hit(
    c: DVec2,
    r: f64,
    a0: f64,
    sweep: f64,
    a: DVec2,
    t: DVec2,
) -> Option<(f64, DVec2)> {
    let m = a - c;
    let b = t.dot(m);
    let disc = b * b - (m.length_squared() - r * r);
    if disc < 0.0 {
        return None;
    }
    let mut best: Option<(f64, DVec2)> = None;
    for s in [-b - disc.sqrt(), -b + disc.sqrt()] {
        let x = a + t * s;
        let ang = angle_of(x - c);
        let u = if sweep >= 0.0 {
            (ang - a0).rem_euclid(TAU)
        } else {
            (a0 - ang).rem_euclid(TAU)
        };
        if u <= sweep.abs() + 1e-12 && best.is_none_or(|(bu, _)| u > bu) {
            best = Some((u.min(sweep.abs()), x));
        }
    }
    best
}

pub(super) fn drop_degenerate(prims: Vec<Prim>) -> Vec<Prim> {
    prims.into_iter().filter(|p| p.length() > 1e-13).collect()
}

/// Arc of radius `r` tangent to the incoming direction `d1` and the outgoing `d2` at the
/// corner `v`: (first tangent point, second tangent point, arc).
pub(super) fn fillet(v: DVec2, d1: DVec2, d2: DVec2, r: f64) -> (DVec2, DVec2, Prim) {
    let delta = signed_angle(d1, d2);
    let t = r * (delta.abs() / 2.0).tan();
    let t1 = v - d1 * t;
    let t2 = v + d2 * t;
    let c = t1 + d1.perp() * (r * delta.signum());
    let arc = Prim::Arc {
        c,
        r,
        a0: angle_of(t1 - c),
        sweep: delta,
    };
    (t1, t2, arc)
}

/// Open polyline through `verts` with the interior vertices rounded by `radii`
/// (0 = sharp). Returns the primitives and the arcs made.
pub(super) fn polyline_with_fillets(verts: &[DVec2], radii: &[f64]) -> (Vec<Prim>, Vec<Prim>) {
    let mut prims = Vec::new();
    let mut arcs = Vec::new();
    let mut from = verts[0];
    for i in 1..verts.len() - 1 {
        let v = verts[i];
        let r = radii.get(i - 1).copied().unwrap_or(0.0);
        let d1 = (v - verts[i - 1]).normalize();
        let d2 = (verts[i + 1] - v).normalize();
        if r > 0.0 && signed_angle(d1, d2).abs() > TANGENT_EPS_RAD {
            let (t1, t2, arc) = fillet(v, d1, d2, r);
            prims.push(Prim::Seg { a: from, b: t1 });
            prims.push(arc);
            arcs.push(arc);
            from = t2;
        } else {
            prims.push(Prim::Seg { a: from, b: v });
            from = v;
        }
    }
    prims.push(Prim::Seg {
        a: from,
        b: verts[verts.len() - 1],
    });
    (drop_degenerate(prims), arcs)
}
