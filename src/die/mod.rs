//! The ECAP die: wall particles and channel geometry built from [`DieSpec`].
//!
//! # Coordinate convention
//!
//! 2D plane strain, metres, f64 everywhere.
//!
//! * The entry channel is vertical and the material moves downward (−y) in it:
//!   [`DieGeometry::entry_dir`] = (0, −1). It occupies x ∈ [−W, 0], y ≥ 0.
//! * The **inner corner** (where the two inner walls meet) is at the origin. The entry
//!   channel's inner wall is the line x = 0 (y ≥ 0), its outer wall is x = −W.
//! * The exit direction [`DieGeometry::exit_dir`] is (0, −1) rotated counter-clockwise by
//!   (180° − Φ): Φ = 90° gives (1, 0) (exit channel y ∈ [−W, 0], x ≥ 0), Φ = 120° gives
//!   (cos 30°, −sin 30°) (down-right, 30° below horizontal), Φ = 180° would be a straight
//!   channel. Φ is the interior angle between the two channel axes (Segal, Iwahashi).
//! * The exit channel's inner (upper) wall leaves the inner corner along the exit direction;
//!   the material lies on its right-hand side, i.e. on the side of
//!   n = (exit_dir.y, −exit_dir.x). The exit outer wall is the line offset by W along n.
//! * The **outer corner** is the intersection of the two outer walls,
//!   (−W, −W·tan((180° − Φ)/2)); for Φ = 90° it is (−W, −W).
//!
//! # Corners and relief
//!
//! * Inner corner: sharp, or rounded by an arc of radius `inner_corner_radius` tangent to
//!   both inner walls (its centre lies in the die steel).
//! * Outer corner ([`OuterCorner`]):
//!   - `Sharp` (Ψ = 0);
//!   - `Arc { psi_deg }`: Iwahashi's outer arc of angle Ψ. The arc is centred at the inner
//!     corner, subtends Ψ and is symmetric about the corner bisector, so its radius is
//!     W / sin((Φ + Ψ)/2). For Ψ = 180° − Φ (the largest allowed value) it is the arc of
//!     radius W tangent to both outer walls (Φ = 90°, Ψ = 90°: the fully rounded corner);
//!     for smaller Ψ it meets the outer walls at a slight kink of (180° − Φ − Ψ)/2 each
//!     (an arc tangent to both walls always subtends exactly 180° − Φ, so no other
//!     construction can give the angle Ψ); Ψ → 0 tends to the sharp corner.
//!   - `Radius { radius }`: an arc of that radius tangent to both outer walls
//!     (0 ≤ radius ≤ W, so the channel never gets narrower than W).
//! * Relief: starting `exit_relief_start` metres along the exit direction from the inner
//!   corner, the exit inner wall turns away from the material (counter-clockwise) by
//!   `exit_relief_deg`, so the exit channel widens downstream. With `exit_relief_start` = 0
//!   the whole exit inner wall is deflected.
//!
//! # Walls and particles
//!
//! There are two walls: [`INNER_WALL`] (top of the entry inner wall → inner corner → end of
//! the exit inner wall) and [`OUTER_WALL`] (top of the entry outer wall → outer corner → end
//! of the exit outer wall), both traversed in the direction of material flow. All wall ends
//! are at y = `entry_length` (entry) or at `exit_length` along the exit direction from the
//! inner corner (exit).
//!
//! Layer k (0-based, k < `wall_layers`) is the curve at distance k·dx from the wall surface on
//! the steel side (the exact offset curve: sharp corners convex toward the steel get round
//! joins, those concave toward the steel are trimmed), sampled at arc-length spacing ≤ dx.
//! Layer 0 lies on the wall surface. Sharp corners sharper than 119° get a particle exactly at
//! the corner. Normals are unit vectors pointing into the channel (toward the material).
//!
//! # Signed distance
//!
//! [`DieGeometry::signed_distance`] is the distance to the nearest wall surface (layer 0),
//! positive on the material side. Beyond the open ends of the channel (above `entry_length`,
//! beyond `exit_length`) the side is taken from the nearest wall end, so the channel behaves
//! as if it continued straight.
//!
//! # Files
//!
//! [`DieSpec`] and its validation are in `spec.rs`, the wall primitives in `geometry.rs`,
//! the wall `Chain` with its offset layers and particle sampling in `chain.rs`, the
//! tests in `tests.rs`; this file builds the die ([`build_die`]) and answers questions about
//! it ([`DieGeometry`]).

use glam::DVec2;
use serde::{Deserialize, Serialize};
use std::ops::Range;

mod chain;
mod geometry;
mod spec;
#[cfg(test)]
mod tests;

use chain::Chain;
use geometry::*;
use spec::validate;
pub use spec::{DieSpec, OuterCorner};

/// Index of the inner wall in [`DieGeometry::walls`] and [`ParticleRun::wall`].
pub const INNER_WALL: usize = 0;
/// Index of the outer wall in [`DieGeometry::walls`] and [`ParticleRun::wall`].
pub const OUTER_WALL: usize = 1;
/// Largest accepted `wall_layers`.
pub const MAX_WALL_LAYERS: u32 = 64;
/// Largest number of wall particles a die may have (guards against a runaway small `dx`).
pub const MAX_WALL_PARTICLES: f64 = 2.0e7;

/// One fixed wall particle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WallParticle {
    /// Position, m.
    pub position: DVec2,
    /// Unit wall normal pointing into the channel (toward the material).
    pub normal: DVec2,
    /// Layer, 0 = on the wall surface, k = k·dx into the steel.
    pub layer: u32,
}

/// A corner arc of the wall surface.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CornerArc {
    /// Centre, m.
    pub center: DVec2,
    /// Radius, m.
    pub radius: f64,
    /// Upstream end (on the entry wall side), m.
    pub start: DVec2,
    /// Downstream end (on the exit wall side), m.
    pub end: DVec2,
    /// Angle subtended, degrees.
    pub angle_deg: f64,
}

/// A run of consecutive particles in [`DieGeometry::particles`]: one wall, one layer, in
/// order along the wall (direction of material flow).
#[derive(Clone, Debug, PartialEq)]
pub struct ParticleRun {
    /// [`INNER_WALL`] or [`OUTER_WALL`].
    pub wall: usize,
    /// Layer.
    pub layer: u32,
    /// Index range in [`DieGeometry::particles`].
    pub range: Range<usize>,
}

/// The built die.
#[derive(Clone, Debug)]
pub struct DieGeometry {
    /// All wall particles, grouped by wall then layer (see [`DieGeometry::runs`]).
    pub particles: Vec<WallParticle>,
    /// The wall surface polylines (layer 0) for drawing, indexed by [`INNER_WALL`] and
    /// [`OUTER_WALL`]; arcs are drawn with 2° steps.
    pub walls: Vec<Vec<DVec2>>,
    /// The inner corner point: the intersection of the (unrounded) inner walls, the origin.
    pub inner_corner: DVec2,
    /// The inner corner arc, when `inner_corner_radius` > 0.
    pub inner_corner_arc: Option<CornerArc>,
    /// The outer corner point: the intersection of the (unrounded) outer walls.
    pub outer_corner: DVec2,
    /// The outer corner arc, when the outer corner is not sharp.
    pub outer_corner_arc: Option<CornerArc>,
    /// Direction of material flow in the entry channel, (0, −1).
    pub entry_dir: DVec2,
    /// Direction of material flow in the exit channel (unit).
    pub exit_dir: DVec2,
    /// Where each wall/layer's particles are in `particles`.
    pub runs: Vec<ParticleRun>,
    /// The specification the die was built from.
    pub spec: DieSpec,
    /// Layer-0 wall surfaces, indexed like `walls`.
    chains: Vec<Chain>,
}

/// The nearest wall-surface point to a position ([`DieGeometry::surface`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint {
    /// Signed distance: positive on the channel (material) side, negative inside the steel.
    pub distance: f64,
    /// The nearest surface point.
    pub point: DVec2,
    /// Unit normal into the channel.
    pub normal: DVec2,
    /// The nearest point is the open end of a wall (the channel's entry or exit), where
    /// "behind the wall" is not defined.
    pub open_end: bool,
}

impl DieGeometry {
    /// Distance from the nearest wall surface; positive inside the channel (material side),
    /// negative inside the die steel.
    pub fn signed_distance(&self, p: DVec2) -> f64 {
        self.surface(p).map_or(f64::INFINITY, |s| s.distance)
    }

    /// The nearest point of the wall surfaces to `p`, with the signed distance and the unit
    /// normal there (pointing into the channel; at a joint of two pieces, their mean).
    pub fn surface(&self, p: DVec2) -> Option<SurfacePoint> {
        let mut best: Option<(f64, usize, usize, DVec2, Loc)> = None;
        for (ci, chain) in self.chains.iter().enumerate() {
            for (pi, prim) in chain.prims.iter().enumerate() {
                let (d, q, loc) = prim.closest(p);
                if best.is_none_or(|b| d < b.0) {
                    best = Some((d, ci, pi, q, loc));
                }
            }
        }
        let (d, ci, pi, q, loc) = best?;
        let chain = &self.chains[ci];
        let n = chain.len();
        let (pseudo, open_end) = match loc {
            Loc::Interior => (chain.normal(chain.prims[pi].tangent_at_point(q)), false),
            Loc::Start if pi > 0 => (chain.normal_end(pi - 1) + chain.normal_start(pi), false),
            Loc::Start => (chain.normal_start(pi), true),
            Loc::End if pi + 1 < n => (chain.normal_end(pi) + chain.normal_start(pi + 1), false),
            Loc::End => (chain.normal_end(pi), true),
        };
        let distance = if (p - q).dot(pseudo) >= 0.0 { d } else { -d };
        Some(SurfacePoint {
            distance,
            point: q,
            normal: pseudo.normalize_or_zero(),
            open_end,
        })
    }

    /// Whether the point is on the material side of the walls (signed distance > 0).
    pub fn inside_channel(&self, p: DVec2) -> bool {
        self.signed_distance(p) > 0.0
    }

    /// The entry channel above y = 0 as an axis-aligned rectangle (min, max):
    /// x ∈ [−W, 0], y ∈ [0, entry_length].
    pub fn entry_rect(&self) -> (DVec2, DVec2) {
        (
            DVec2::new(-self.spec.channel_width, 0.0),
            DVec2::new(0.0, self.spec.entry_length),
        )
    }

    /// Height of a punch's first row: `gap` above the highest of the body particles `xs`
    /// that lie in the entry channel's width (−∞ when none does; the scene check refuses
    /// that).
    pub fn punch_start_y(&self, xs: &[DVec2], gap: f64) -> f64 {
        let (lo, hi) = self.entry_rect();
        let top = xs
            .iter()
            .filter(|x| x.x >= lo.x && x.x <= hi.x)
            .map(|x| x.y)
            .fold(f64::NEG_INFINITY, f64::max);
        top + gap
    }

    /// Distance from `p` to the inner corner point [`DieGeometry::inner_corner`] (the sharp
    /// intersection of the inner walls, also when the corner is rounded).
    pub fn distance_to_inner_corner(&self, p: DVec2) -> f64 {
        p.distance(self.inner_corner)
    }

    /// The Segal shear plane: the segment from the inner corner to the outer corner (the sharp
    /// intersections of the inner and of the outer walls).
    pub fn shear_plane(&self) -> (DVec2, DVec2) {
        (self.inner_corner, self.outer_corner)
    }
}

/// Builds the die from its specification with wall particles spaced `dx` (m).
pub fn build_die(spec: &DieSpec, dx: f64) -> Result<DieGeometry, crate::error::Invalid> {
    validate(spec, dx)?;
    let w = spec.channel_width;
    let theta = (180.0 - spec.crossing_angle_deg).to_radians();
    let entry_dir = DVec2::new(0.0, -1.0);
    let (sin_t, cos_t) = (snap(theta.sin()), snap(theta.cos()));
    let exit_dir = DVec2::new(sin_t, -cos_t);
    let n_exit = right_normal(exit_dir);
    let relief = spec.exit_relief_deg.to_radians();

    // Inner wall: material on the right.
    let a = DVec2::new(0.0, spec.entry_length);
    let origin = DVec2::ZERO;
    let (inner_verts, inner_radii) = if relief > 0.0 && spec.exit_relief_start > 0.0 {
        let k = exit_dir * spec.exit_relief_start;
        let dir = rotate(exit_dir, relief);
        let end = k + dir * ((spec.exit_length - spec.exit_relief_start) / relief.cos());
        (vec![a, origin, k, end], vec![spec.inner_corner_radius, 0.0])
    } else {
        let dir = rotate(exit_dir, relief);
        let end = dir * (spec.exit_length / dir.dot(exit_dir));
        (vec![a, origin, end], vec![spec.inner_corner_radius])
    };
    let (inner_prims, inner_arcs) = polyline_with_fillets(&inner_verts, &inner_radii);
    let inner_chain = Chain::new(inner_prims, 1.0);

    // Outer wall: material on the left.
    let b = DVec2::new(-w, spec.entry_length);
    // tan(θ/2) = (1 − cos θ)/sin θ, exact for the usual angles once sin/cos are snapped.
    let outer_corner = DVec2::new(-w, -w * (1.0 - cos_t) / sin_t);
    let f = n_exit * w + exit_dir * spec.exit_length;
    let (outer_prims, outer_arc) = match spec.outer_corner {
        OuterCorner::Arc { psi_deg } if psi_deg > 0.0 => {
            let psi = psi_deg.to_radians();
            let phi = spec.crossing_angle_deg.to_radians();
            let r = w / ((phi + psi) / 2.0).sin();
            let s1 = DVec2::new(-w, -(r * r - w * w).max(0.0).sqrt());
            let bis = outer_corner.normalize();
            let s2 = 2.0 * s1.dot(bis) * bis - s1;
            let a1 = angle_of(s1);
            let sweep = wrap_pi(angle_of(s2) - a1);
            let arc = Prim::Arc {
                c: origin,
                r,
                a0: a1,
                sweep,
            };
            let prims = vec![Prim::Seg { a: b, b: s1 }, arc, Prim::Seg { a: s2, b: f }];
            (drop_degenerate(prims), Some(arc))
        }
        OuterCorner::Radius { radius } if radius > 0.0 => {
            let (prims, arcs) = polyline_with_fillets(&[b, outer_corner, f], &[radius]);
            (prims, arcs.first().copied())
        }
        _ => (polyline_with_fillets(&[b, outer_corner, f], &[0.0]).0, None),
    };
    let outer_chain = Chain::new(outer_prims, -1.0);

    let chains = vec![inner_chain, outer_chain];
    let mut particles = Vec::new();
    let mut runs = Vec::new();
    for (wi, chain) in chains.iter().enumerate() {
        for layer in 0..spec.wall_layers {
            let start = particles.len();
            let offset = chain.offset(f64::from(layer) * dx);
            offset.sample(dx, layer, &mut particles);
            runs.push(ParticleRun {
                wall: wi,
                layer,
                range: start..particles.len(),
            });
        }
    }
    let walls = chains.iter().map(Chain::polyline).collect();
    Ok(DieGeometry {
        particles,
        walls,
        inner_corner: origin,
        inner_corner_arc: inner_arcs.first().map(Prim::corner_arc),
        outer_corner,
        outer_corner_arc: outer_arc.as_ref().map(Prim::corner_arc),
        entry_dir,
        exit_dir,
        runs,
        spec: spec.clone(),
        chains,
    })
}
