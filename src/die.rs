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

use glam::DVec2;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};
use std::ops::Range;

/// Index of the inner wall in [`DieGeometry::walls`] and [`ParticleRun::wall`].
pub const INNER_WALL: usize = 0;
/// Index of the outer wall in [`DieGeometry::walls`] and [`ParticleRun::wall`].
pub const OUTER_WALL: usize = 1;
/// Largest accepted `wall_layers`.
pub const MAX_WALL_LAYERS: u32 = 64;
/// Largest number of wall particles a die may have (guards against a runaway small `dx`).
pub const MAX_WALL_PARTICLES: f64 = 2.0e7;

/// Smallest crossing angle Φ accepted, degrees.
const PHI_MIN_DEG: f64 = 60.0;
/// Largest crossing angle Φ accepted, degrees.
const PHI_MAX_DEG: f64 = 150.0;
/// Largest relief angle accepted, degrees.
const RELIEF_MAX_DEG: f64 = 10.0;
/// Corners turning by more than this get a particle exactly on the corner point.
const ANCHOR_TURN_RAD: f64 = 61.0 * PI / 180.0;
/// Below this turn angle two primitives are considered tangent-continuous.
const TANGENT_EPS_RAD: f64 = 1e-9;
/// Angular step of the drawing polylines along arcs.
const DRAW_ARC_STEP_RAD: f64 = 2.0 * PI / 180.0;

/// Outer corner of the die (where the two outer walls meet).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum OuterCorner {
    /// Sharp corner (Ψ = 0).
    Sharp,
    /// Iwahashi's outer arc of angle Ψ, centred at the inner corner (see the module doc).
    Arc {
        /// Ψ, degrees, 0..=(180 − Φ).
        psi_deg: f64,
    },
    /// Arc of the given radius tangent to both outer walls.
    Radius {
        /// Radius, m, 0..=W.
        radius: f64,
    },
}

fn default_relief_deg() -> f64 {
    3.0
}

/// Parameters of an ECAP die.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DieSpec {
    /// Channel width W, m (paper: 0.010).
    pub channel_width: f64,
    /// Crossing angle Φ between the channel axes, degrees, 60..=150.
    pub crossing_angle_deg: f64,
    /// Outer corner shape.
    pub outer_corner: OuterCorner,
    /// Inner corner radius, m, ≥ 0 (0 = sharp). Default 0.
    #[serde(default)]
    pub inner_corner_radius: f64,
    /// Relief angle of the exit inner wall, degrees, 0..=10. Default 3.
    #[serde(default = "default_relief_deg")]
    pub exit_relief_deg: f64,
    /// Where the relief starts, m along the exit direction from the inner corner. Default 0.
    #[serde(default)]
    pub exit_relief_start: f64,
    /// Length of the entry channel walls above the inner corner (y from 0 to this), m.
    pub entry_length: f64,
    /// Length of the exit channel walls measured along the exit direction, m.
    pub exit_length: f64,
    /// Number of layers of wall particles (spaced dx, going outward), ≥ 1.
    pub wall_layers: u32,
}

impl DieSpec {
    /// The die of the paper: W = 10 mm, Φ = 90°, sharp corners, 3° relief from the inner
    /// corner, 60 mm entry and exit walls, one wall layer.
    pub fn paper() -> Self {
        Self {
            channel_width: 0.010,
            crossing_angle_deg: 90.0,
            outer_corner: OuterCorner::Sharp,
            inner_corner_radius: 0.0,
            exit_relief_deg: 3.0,
            exit_relief_start: 0.0,
            entry_length: 0.06,
            exit_length: 0.06,
            wall_layers: 1,
        }
    }
}

/// An invalid die specification or particle spacing.
#[derive(thiserror::Error, Debug, Clone, PartialEq)]
pub enum DieError {
    /// A parameter outside its allowed range.
    #[error("die.{field} = {value}: allowed {allowed}")]
    OutOfRange {
        /// Field name (dotted inside `die`).
        field: &'static str,
        /// Value given.
        value: f64,
        /// What is allowed.
        allowed: String,
    },
    /// `wall_layers` outside 1..=[`MAX_WALL_LAYERS`].
    #[error("die.wall_layers = {value}: allowed 1..={max}")]
    WallLayers {
        /// Value given.
        value: u32,
        /// Largest allowed value.
        max: u32,
    },
    /// Particle spacing outside 0 < dx ≤ W/4.
    #[error("dx = {value}: allowed 0 < dx <= channel_width/4 = {max}")]
    Spacing {
        /// Value given.
        value: f64,
        /// Largest allowed value (W/4).
        max: f64,
    },
    /// Particle spacing so fine that the die would exceed [`MAX_WALL_PARTICLES`].
    #[error("dx = {value}: allowed >= {min} (at most {MAX_WALL_PARTICLES} wall particles)")]
    SpacingTooFine {
        /// Value given.
        value: f64,
        /// Smallest allowed value for this die.
        min: f64,
    },
    /// A corner radius or angle too large for the channel.
    #[error("die.{field} = {value}: allowed {allowed} ({reason})")]
    TooLarge {
        /// Field name (dotted inside `die`).
        field: &'static str,
        /// Value given.
        value: f64,
        /// What is allowed.
        allowed: String,
        /// Why.
        reason: &'static str,
    },
}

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
pub fn build_die(spec: &DieSpec, dx: f64) -> Result<DieGeometry, DieError> {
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

fn out_of_range(field: &'static str, value: f64, allowed: String) -> DieError {
    DieError::OutOfRange {
        field,
        value,
        allowed,
    }
}

/// Rounds a length to the nanometre for messages.
fn round_m(x: f64) -> f64 {
    (x * 1e9).round() / 1e9
}

/// Checks every parameter; NaN and infinities are rejected by the range checks.
fn validate(spec: &DieSpec, dx: f64) -> Result<(), DieError> {
    let w = spec.channel_width;
    if !(w.is_finite() && w > 0.0) {
        return Err(out_of_range("channel_width", w, "> 0 (m, finite)".into()));
    }
    let phi = spec.crossing_angle_deg;
    if !((PHI_MIN_DEG..=PHI_MAX_DEG).contains(&phi)) {
        return Err(out_of_range(
            "crossing_angle_deg",
            phi,
            format!("{PHI_MIN_DEG}..={PHI_MAX_DEG}"),
        ));
    }
    for (field, v) in [
        ("entry_length", spec.entry_length),
        ("exit_length", spec.exit_length),
    ] {
        if !(v.is_finite() && v >= w) {
            return Err(out_of_range(
                field,
                v,
                format!(">= channel_width = {w} (m, finite)"),
            ));
        }
    }
    let relief = spec.exit_relief_deg;
    if !((0.0..=RELIEF_MAX_DEG).contains(&relief)) {
        return Err(out_of_range(
            "exit_relief_deg",
            relief,
            format!("0..={RELIEF_MAX_DEG}"),
        ));
    }
    let rs = spec.exit_relief_start;
    if !(rs >= 0.0 && rs < spec.exit_length) {
        return Err(out_of_range(
            "exit_relief_start",
            rs,
            format!("0 <= value < exit_length = {}", spec.exit_length),
        ));
    }
    if spec.wall_layers == 0 || spec.wall_layers > MAX_WALL_LAYERS {
        return Err(DieError::WallLayers {
            value: spec.wall_layers,
            max: MAX_WALL_LAYERS,
        });
    }
    let dx_max = w / 4.0;
    if !(dx > 0.0 && dx <= dx_max * (1.0 + 1e-12)) {
        return Err(DieError::Spacing {
            value: dx,
            max: dx_max,
        });
    }
    // Upper bound of the total wall length (outer walls reach at most ~1.8 W below y = 0).
    let layer_len = 2.0 * (spec.entry_length + spec.exit_length) + 4.0 * w;
    let min_dx = f64::from(spec.wall_layers) * layer_len / MAX_WALL_PARTICLES;
    if dx < min_dx {
        return Err(DieError::SpacingTooFine {
            value: dx,
            min: min_dx,
        });
    }
    match spec.outer_corner {
        OuterCorner::Sharp => {}
        OuterCorner::Arc { psi_deg } => {
            let max = 180.0 - phi;
            if !(psi_deg >= 0.0 && psi_deg.is_finite()) {
                return Err(out_of_range(
                    "outer_corner.psi_deg",
                    psi_deg,
                    format!("0..=(180 - crossing_angle_deg) = {max}"),
                ));
            }
            if psi_deg > max * (1.0 + 1e-12) {
                return Err(DieError::TooLarge {
                    field: "outer_corner.psi_deg",
                    value: psi_deg,
                    allowed: format!("0..=(180 - crossing_angle_deg) = {max}"),
                    reason: "an outer arc cannot turn by more than the channels do",
                });
            }
        }
        OuterCorner::Radius { radius } => {
            if !(radius >= 0.0 && radius.is_finite()) {
                return Err(out_of_range(
                    "outer_corner.radius",
                    radius,
                    format!("0..=channel_width = {w} (m)"),
                ));
            }
            if radius > w * (1.0 + 1e-12) {
                return Err(DieError::TooLarge {
                    field: "outer_corner.radius",
                    value: radius,
                    allowed: format!("0..=channel_width = {w} (m)"),
                    reason: "a larger outer radius would make the channel narrower than W",
                });
            }
        }
    }
    let ri = spec.inner_corner_radius;
    if !(ri >= 0.0 && ri.is_finite()) {
        return Err(out_of_range(
            "inner_corner_radius",
            ri,
            ">= 0 (m, finite)".into(),
        ));
    }
    let kinked = relief > 0.0 && rs > 0.0;
    // Steel angle at the inner corner and the room for the arc's tangent points.
    let steel_angle = if relief > 0.0 && !kinked {
        phi - relief
    } else {
        phi
    }
    .to_radians();
    let room = spec
        .entry_length
        .min(if kinked { rs } else { spec.exit_length });
    let ri_max = room * (steel_angle / 2.0).tan();
    if ri > ri_max * (1.0 + 1e-12) {
        return Err(DieError::TooLarge {
            field: "inner_corner_radius",
            value: ri,
            allowed: format!("0..={} (m)", round_m(ri_max)),
            reason: "the arc's tangent points must lie on the straight inner walls, \
                     within entry_length and before exit_relief_start / exit_length",
        });
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// Geometry primitives
// ---------------------------------------------------------------------------------------

/// Where on a primitive the closest point lies.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Loc {
    Start,
    Interior,
    End,
}

/// A piece of wall surface, oriented in the direction of travel.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Prim {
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

fn right_normal(v: DVec2) -> DVec2 {
    DVec2::new(v.y, -v.x)
}

fn rotate(v: DVec2, a: f64) -> DVec2 {
    let (s, c) = a.sin_cos();
    DVec2::new(v.x * c - v.y * s, v.x * s + v.y * c)
}

/// Rounds sines/cosines within 1e-15 of 0 or ±1 to those values (Φ = 90° gives exact axes).
fn snap(x: f64) -> f64 {
    for v in [0.0, 1.0, -1.0] {
        if (x - v).abs() < 1e-15 {
            return v;
        }
    }
    x
}

fn angle_of(v: DVec2) -> f64 {
    v.y.atan2(v.x)
}

fn unit(a: f64) -> DVec2 {
    DVec2::new(a.cos(), a.sin())
}

/// Wraps an angle into (−π, π].
fn wrap_pi(a: f64) -> f64 {
    let r = (a + PI).rem_euclid(TAU) - PI;
    if r <= -PI { r + TAU } else { r }
}

/// Signed angle from `u` to `v` (counter-clockwise positive).
fn signed_angle(u: DVec2, v: DVec2) -> f64 {
    u.perp_dot(v).atan2(u.dot(v))
}

impl Prim {
    fn start(&self) -> DVec2 {
        match *self {
            Prim::Seg { a, .. } => a,
            Prim::Arc { c, r, a0, .. } => c + unit(a0) * r,
        }
    }

    fn end(&self) -> DVec2 {
        match *self {
            Prim::Seg { b, .. } => b,
            Prim::Arc { c, r, a0, sweep } => c + unit(a0 + sweep) * r,
        }
    }

    fn length(&self) -> f64 {
        match *self {
            Prim::Seg { a, b } => a.distance(b),
            Prim::Arc { r, sweep, .. } => r * sweep.abs(),
        }
    }

    /// Point at arc length `s` from the start.
    fn point(&self, s: f64) -> DVec2 {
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
    fn tangent(&self, s: f64) -> DVec2 {
        match *self {
            Prim::Seg { a, b } => (b - a).normalize_or_zero(),
            Prim::Arc { r, a0, sweep, .. } => arc_tangent(a0 + sweep.signum() * s / r, sweep),
        }
    }

    /// Unit tangent at a point on the primitive.
    fn tangent_at_point(&self, q: DVec2) -> DVec2 {
        match *self {
            Prim::Seg { a, b } => (b - a).normalize_or_zero(),
            Prim::Arc { c, sweep, .. } => arc_tangent(angle_of(q - c), sweep),
        }
    }

    fn tangent_start(&self) -> DVec2 {
        self.tangent(0.0)
    }

    fn tangent_end(&self) -> DVec2 {
        self.tangent(self.length())
    }

    /// Closest point to `p`: distance, point, and where it lies.
    fn closest(&self, p: DVec2) -> (f64, DVec2, Loc) {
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
    fn offset(&self, side: f64, d: f64) -> Option<Prim> {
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

    fn corner_arc(&self) -> CornerArc {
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

fn arc_tangent(angle: f64, sweep: f64) -> DVec2 {
    DVec2::new(-angle.sin(), angle.cos()) * sweep.signum()
}

/// Where the line through `a` with direction `t` crosses the arc, as (angle from the arc
/// start, point); the crossing farthest along the arc.
fn arc_line_hit(c: DVec2, r: f64, a0: f64, sweep: f64, a: DVec2, t: DVec2) -> Option<(f64, DVec2)> {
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

fn drop_degenerate(prims: Vec<Prim>) -> Vec<Prim> {
    prims.into_iter().filter(|p| p.length() > 1e-13).collect()
}

/// Arc of radius `r` tangent to the incoming direction `d1` and the outgoing `d2` at the
/// corner `v`: (first tangent point, second tangent point, arc).
fn fillet(v: DVec2, d1: DVec2, d2: DVec2, r: f64) -> (DVec2, DVec2, Prim) {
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
fn polyline_with_fillets(verts: &[DVec2], radii: &[f64]) -> (Vec<Prim>, Vec<Prim>) {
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

/// A connected wall curve. `side` = +1 when the material is on the right of the direction
/// of travel, −1 when on the left; normals (into the material) are `side`·right normal.
#[derive(Clone, Debug)]
struct Chain {
    prims: Vec<Prim>,
    side: f64,
}

impl Chain {
    fn new(prims: Vec<Prim>, side: f64) -> Self {
        Self { prims, side }
    }

    fn len(&self) -> usize {
        self.prims.len()
    }

    fn normal(&self, tangent: DVec2) -> DVec2 {
        right_normal(tangent) * self.side
    }

    fn normal_start(&self, i: usize) -> DVec2 {
        self.normal(self.prims[i].tangent_start())
    }

    fn normal_end(&self, i: usize) -> DVec2 {
        self.normal(self.prims[i].tangent_end())
    }

    /// The curve at distance `d` on the steel side.
    fn offset(&self, d: f64) -> Chain {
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
    fn eval(&self, s: f64, cum: &[f64]) -> (DVec2, DVec2) {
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
    fn sample(&self, dx: f64, layer: u32, out: &mut Vec<WallParticle>) {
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
    fn polyline(&self) -> Vec<DVec2> {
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

#[cfg(test)]
mod tests {
    use super::*;

    const W: f64 = 0.01;
    const PHIS: [f64; 7] = [60.0, 75.0, 90.0, 105.0, 120.0, 135.0, 150.0];

    fn spec(phi: f64, outer: OuterCorner) -> DieSpec {
        DieSpec {
            channel_width: W,
            crossing_angle_deg: phi,
            outer_corner: outer,
            inner_corner_radius: 0.0,
            exit_relief_deg: 3.0,
            exit_relief_start: 0.0,
            entry_length: 0.05,
            exit_length: 0.05,
            wall_layers: 1,
        }
    }

    fn outer_variants(phi: f64) -> Vec<OuterCorner> {
        vec![
            OuterCorner::Sharp,
            OuterCorner::Arc {
                psi_deg: (180.0 - phi) / 2.0,
            },
            OuterCorner::Arc { psi_deg: 3.0 },
            OuterCorner::Arc {
                psi_deg: 180.0 - phi,
            },
            OuterCorner::Radius { radius: W / 2.0 },
            OuterCorner::Radius { radius: W },
        ]
    }

    fn run_particles(g: &DieGeometry, wall: usize, layer: u32) -> &[WallParticle] {
        let run = g
            .runs
            .iter()
            .find(|r| r.wall == wall && r.layer == layer)
            .expect("run exists");
        &g.particles[run.range.clone()]
    }

    /// Requirements 1 and 3, plus: layer k lies at signed distance −k·dx.
    #[test]
    fn no_gaps_no_duplicates_normals_inward_layers_offset() {
        let dx = W / 8.0;
        for phi in PHIS {
            for outer in outer_variants(phi) {
                for (ri, rs) in [(0.0, 0.0), (0.002, 0.0), (0.0, 0.02), (0.003, 0.02)] {
                    let mut s = spec(phi, outer);
                    s.inner_corner_radius = ri;
                    s.exit_relief_start = rs;
                    s.wall_layers = 3;
                    let g = build_die(&s, dx).unwrap();
                    let ctx = format!("phi {phi} {outer:?} ri {ri} rs {rs}");
                    assert_eq!(g.runs.len(), 6, "{ctx}");
                    for run in &g.runs {
                        let ps = &g.particles[run.range.clone()];
                        assert!(ps.len() > 10, "{ctx}");
                        for pair in ps.windows(2) {
                            let d = pair[0].position.distance(pair[1].position);
                            assert!(d <= 1.05 * dx, "{ctx} run {run:?}: gap {d} at {pair:?}");
                        }
                    }
                    for (i, a) in g.particles.iter().enumerate() {
                        for b in &g.particles[i + 1..] {
                            let d = a.position.distance(b.position);
                            assert!(d >= 0.5 * dx, "{ctx}: {d} between {a:?} and {b:?}");
                        }
                    }
                    for p in &g.particles {
                        assert!((p.normal.length() - 1.0).abs() < 1e-12, "{ctx}: {p:?}");
                        let sd = g.signed_distance(p.position);
                        let sd_in = g.signed_distance(p.position + 0.5 * dx * p.normal);
                        assert!(sd_in > sd, "{ctx}: normal of {p:?} ({sd} -> {sd_in})");
                        let want = -f64::from(p.layer) * dx;
                        assert!((sd - want).abs() < 1e-9, "{ctx}: {p:?} sd {sd} want {want}");
                    }
                }
            }
        }
    }

    /// Principal direction of a point set, oriented along `hint`.
    fn fit_dir(pts: &[DVec2], hint: DVec2) -> DVec2 {
        assert!(pts.len() >= 3);
        let m = pts.iter().copied().sum::<DVec2>() / pts.len() as f64;
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for p in pts {
            let d = *p - m;
            sxx += d.x * d.x;
            sxy += d.x * d.y;
            syy += d.y * d.y;
        }
        let a = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        let d = unit(a);
        if d.dot(hint) < 0.0 { -d } else { d }
    }

    fn angle_deg(u: DVec2, v: DVec2) -> f64 {
        signed_angle(u, v).abs().to_degrees()
    }

    /// Requirement 2.
    #[test]
    fn exit_wall_makes_angle_phi_and_relief_deviates() {
        let dx = W / 10.0;
        for phi in PHIS {
            for ri in [0.0, 0.003] {
                let mut s = spec(phi, OuterCorner::Sharp);
                s.inner_corner_radius = ri;
                s.exit_relief_start = 0.025;
                s.exit_relief_deg = 3.0;
                let g = build_die(&s, dx).unwrap();
                let e = g.exit_dir;
                let margin = ri * 2.0 + dx;
                let inner = run_particles(&g, INNER_WALL, 0);
                let entry: Vec<DVec2> = inner
                    .iter()
                    .map(|p| p.position)
                    .filter(|p| p.x.abs() < 1e-12 && p.y > margin)
                    .collect();
                let pre: Vec<DVec2> = inner
                    .iter()
                    .map(|p| p.position)
                    .filter(|p| {
                        let t = p.dot(e);
                        p.x > 1e-9 && t > margin && t < s.exit_relief_start - dx
                    })
                    .collect();
                let post: Vec<DVec2> = inner
                    .iter()
                    .map(|p| p.position)
                    .filter(|p| p.x > 1e-9 && p.dot(e) > s.exit_relief_start + dx)
                    .collect();
                let up = fit_dir(&entry, DVec2::Y);
                let d_pre = fit_dir(&pre, e);
                let d_post = fit_dir(&post, e);
                assert!((angle_deg(up, DVec2::Y)).abs() < 1e-9);
                let a = angle_deg(up, d_pre);
                assert!((a - phi).abs() < 0.1, "phi {phi} ri {ri}: {a}");
                let r = signed_angle(d_pre, d_post).to_degrees();
                // Counter-clockwise = away from the material (which is on the right).
                assert!((r - 3.0).abs() < 0.1, "phi {phi} ri {ri}: relief {r}");
            }
        }
        // Relief from the corner (default start 0): whole exit inner wall deflected.
        let g = build_die(&DieSpec::paper(), W / 10.0).unwrap();
        let pts: Vec<DVec2> = run_particles(&g, INNER_WALL, 0)
            .iter()
            .map(|p| p.position)
            .filter(|p| p.x > 1e-6)
            .collect();
        let d = fit_dir(&pts, g.exit_dir);
        assert!((signed_angle(g.exit_dir, d).to_degrees() - 3.0).abs() < 0.1);
    }

    /// Requirement 4.
    #[test]
    fn inside_outside_points() {
        for phi in PHIS {
            for outer in outer_variants(phi) {
                let s = spec(phi, outer);
                let g = build_die(&s, W / 8.0).unwrap();
                let c = DVec2::new(-W / 2.0, s.entry_length / 2.0);
                assert!(g.inside_channel(c));
                assert!((g.signed_distance(c) - W / 2.0).abs() < 1e-12);
                let n = right_normal(g.exit_dir);
                let mouth_mid = g.inner_corner + n * (W / 2.0);
                let p = mouth_mid + g.exit_dir * (3.0 * W);
                assert!(g.inside_channel(p), "phi {phi} {outer:?}");
                let sd = g.signed_distance(p);
                assert!(sd > 0.4 * W && sd < 0.6 * W, "phi {phi}: {sd}");
                // Behind the walls.
                assert!(!g.inside_channel(DVec2::new(-W - 1e-3, 0.02)));
                assert!(!g.inside_channel(DVec2::new(1e-3, 0.02)));
                assert!(!g.inside_channel(mouth_mid + g.exit_dir * (3.0 * W) + n * W));
                // Beyond the open ends the channel continues straight.
                assert!(g.inside_channel(DVec2::new(-W / 2.0, s.entry_length + W)));
                assert!(g.inside_channel(p + g.exit_dir * s.exit_length));
            }
        }
        let g = build_die(&spec(90.0, OuterCorner::Sharp), W / 8.0).unwrap();
        assert!(!g.inside_channel(DVec2::new(1e-3, 1e-3)));
        assert!(g.signed_distance(DVec2::new(1e-3, 1e-3)) < 0.0);
        // Below the exit outer wall: 1 mm into the steel.
        let sd = g.signed_distance(DVec2::new(0.02, -W - 1e-3));
        assert!((sd + 1e-3).abs() < 1e-12, "{sd}");
        // Beyond the sharp outer corner: distance to the corner point.
        let sd = g.signed_distance(DVec2::new(-W - 1e-3, -W - 1e-3));
        assert!((sd + 1e-3 * 2f64.sqrt()).abs() < 1e-12, "{sd}");
        // Behind a wall inside the die: not an open end. Beyond the end of the exit channel
        // and below its outer wall's line, the nearest point is the wall's open end: material
        // there has left the die (not counted as a wall crossing).
        let s_in = g.surface(DVec2::new(0.02, -W - 1e-3)).unwrap();
        assert!(s_in.distance < 0.0 && !s_in.open_end, "{s_in:?}");
        assert!((s_in.normal - DVec2::Y).length() < 1e-12, "{s_in:?}");
        let s_out = g.surface(DVec2::new(0.06 + 5e-3, -W - 3e-3)).unwrap();
        assert!(s_out.open_end, "{s_out:?}");
        // entry_rect and distance_to_inner_corner.
        let (lo, hi) = g.entry_rect();
        assert_eq!(lo, DVec2::new(-W, 0.0));
        assert_eq!(hi, DVec2::new(0.0, 0.05));
        assert!((g.distance_to_inner_corner(DVec2::new(3e-3, -4e-3)) - 5e-3).abs() < 1e-15);
    }

    /// Requirement 5, and the outer corner for other angles.
    #[test]
    fn segal_shear_plane() {
        let mut s = spec(90.0, OuterCorner::Sharp);
        s.exit_relief_deg = 0.0;
        let g = build_die(&s, W / 8.0).unwrap();
        let (a, b) = g.shear_plane();
        assert!(a.distance(DVec2::ZERO) < 1e-15);
        assert_eq!(b, DVec2::new(-W, -W));
        assert_eq!(g.exit_dir, DVec2::X);
        // Φ = 120°: exit 30° below horizontal; the outer corner is on both outer walls.
        let g = build_die(&spec(120.0, OuterCorner::Sharp), W / 8.0).unwrap();
        let e = g.exit_dir;
        assert!(e.distance(DVec2::new(30f64.to_radians().cos(), -0.5)) < 1e-15);
        let (_, b) = g.shear_plane();
        assert!((b.x + W).abs() < 1e-15);
        assert!((b.dot(right_normal(e)) - W).abs() < 1e-15);
        assert!((angle_deg(DVec2::Y, e) - 120.0).abs() < 1e-12);
    }

    /// Outer-corner constructions: Iwahashi arc radius and Ψ, tangent radius, equivalence of
    /// Ψ = 180 − Φ with the radius-W arc.
    #[test]
    fn outer_corner_arcs() {
        for phi in PHIS {
            let psi = (180.0 - phi) / 3.0;
            let g = build_die(&spec(phi, OuterCorner::Arc { psi_deg: psi }), W / 8.0).unwrap();
            let arc = g.outer_corner_arc.unwrap();
            let want_r = W / ((phi + psi).to_radians() / 2.0).sin();
            assert!((arc.radius - want_r).abs() < 1e-15);
            assert!((arc.angle_deg - psi).abs() < 1e-9);
            assert!(arc.center.length() < 1e-15);
            assert!((arc.start.x + W).abs() < 1e-15);
            assert!((arc.end.dot(right_normal(g.exit_dir)) - W).abs() < 1e-15);
            // Radius-W tangent arc equals the Ψ = 180 − Φ Iwahashi arc.
            let a = build_die(
                &spec(
                    phi,
                    OuterCorner::Arc {
                        psi_deg: 180.0 - phi,
                    },
                ),
                W / 8.0,
            )
            .unwrap();
            let b = build_die(&spec(phi, OuterCorner::Radius { radius: W }), W / 8.0).unwrap();
            let (pa, pb) = (&a.particles, &b.particles);
            assert_eq!(pa.len(), pb.len());
            for (x, y) in pa.iter().zip(pb) {
                assert!(x.position.distance(y.position) < 1e-12);
            }
            let arc = b.outer_corner_arc.unwrap();
            assert!((arc.angle_deg - (180.0 - phi)).abs() < 1e-9);
            assert!((arc.radius - W).abs() < 1e-15);
            // Ψ = 0 is the sharp corner.
            let a = build_die(&spec(phi, OuterCorner::Arc { psi_deg: 0.0 }), W / 8.0).unwrap();
            let b = build_die(&spec(phi, OuterCorner::Sharp), W / 8.0).unwrap();
            assert!(a.outer_corner_arc.is_none());
            assert_eq!(a.particles, b.particles);
        }
        let mut s = spec(90.0, OuterCorner::Sharp);
        s.inner_corner_radius = 0.002;
        let g = build_die(&s, W / 8.0).unwrap();
        let arc = g.inner_corner_arc.unwrap();
        assert!(g.inner_corner.length() < 1e-15);
        assert!((arc.radius - 0.002).abs() < 1e-15);
        // Relief from the corner: arc between x = 0 and the 3° deflected wall.
        assert!((arc.angle_deg - 93.0).abs() < 1e-9);
        assert!(arc.start.x.abs() < 1e-15 && arc.start.y > 0.0);
        // The rounded corner gives material the place of the sharp steel corner.
        assert!(g.inside_channel(DVec2::new(1e-4, 1e-4)));
        s.inner_corner_radius = 0.0;
        let g = build_die(&s, W / 8.0).unwrap();
        assert!(!g.inside_channel(DVec2::new(1e-4, 1e-4)));
    }

    /// Requirement 6.
    #[test]
    fn bad_input_is_reported() {
        let dx = W / 8.0;
        let cases: Vec<(DieSpec, f64, &str, &str)> = vec![
            (
                spec(45.0, OuterCorner::Sharp),
                dx,
                "die.crossing_angle_deg = 45",
                "allowed 60..=150",
            ),
            (
                DieSpec {
                    channel_width: 0.0,
                    ..spec(90.0, OuterCorner::Sharp)
                },
                dx,
                "die.channel_width = 0",
                "allowed > 0",
            ),
            (
                DieSpec {
                    channel_width: -0.01,
                    ..spec(90.0, OuterCorner::Sharp)
                },
                dx,
                "die.channel_width = -0.01",
                "allowed > 0",
            ),
            (
                DieSpec {
                    wall_layers: 0,
                    ..spec(90.0, OuterCorner::Sharp)
                },
                dx,
                "die.wall_layers = 0",
                "allowed 1..=64",
            ),
            (
                spec(90.0, OuterCorner::Sharp),
                0.0,
                "dx = 0",
                "allowed 0 < dx <= channel_width/4 = 0.0025",
            ),
            (
                spec(90.0, OuterCorner::Sharp),
                -1e-3,
                "dx = -0.001",
                "allowed 0 < dx",
            ),
            (
                spec(90.0, OuterCorner::Sharp),
                0.003,
                "dx = 0.003",
                "allowed 0 < dx <= channel_width/4 = 0.0025",
            ),
            (
                spec(90.0, OuterCorner::Radius { radius: 0.015 }),
                dx,
                "die.outer_corner.radius = 0.015",
                "allowed 0..=channel_width = 0.01",
            ),
            (
                spec(90.0, OuterCorner::Arc { psi_deg: 100.0 }),
                dx,
                "die.outer_corner.psi_deg = 100",
                "allowed 0..=(180 - crossing_angle_deg) = 90",
            ),
            (
                DieSpec {
                    inner_corner_radius: 0.1,
                    ..spec(90.0, OuterCorner::Sharp)
                },
                dx,
                "die.inner_corner_radius = 0.1",
                "allowed 0..=",
            ),
            (
                DieSpec {
                    inner_corner_radius: 0.015,
                    exit_relief_start: 0.01,
                    ..spec(90.0, OuterCorner::Sharp)
                },
                dx,
                "die.inner_corner_radius = 0.015",
                "allowed 0..=0.01",
            ),
            (
                DieSpec {
                    exit_relief_deg: 12.0,
                    ..spec(90.0, OuterCorner::Sharp)
                },
                dx,
                "die.exit_relief_deg = 12",
                "allowed 0..=10",
            ),
            (
                DieSpec {
                    exit_relief_start: 0.06,
                    ..spec(90.0, OuterCorner::Sharp)
                },
                dx,
                "die.exit_relief_start = 0.06",
                "allowed 0 <= value < exit_length = 0.05",
            ),
            (
                DieSpec {
                    entry_length: 0.005,
                    ..spec(90.0, OuterCorner::Sharp)
                },
                dx,
                "die.entry_length = 0.005",
                "allowed >= channel_width = 0.01",
            ),
            (
                DieSpec {
                    crossing_angle_deg: f64::NAN,
                    ..spec(90.0, OuterCorner::Sharp)
                },
                dx,
                "die.crossing_angle_deg = NaN",
                "allowed 60..=150",
            ),
            (
                DieSpec {
                    exit_length: f64::INFINITY,
                    ..spec(90.0, OuterCorner::Sharp)
                },
                dx,
                "die.exit_length = inf",
                "allowed >=",
            ),
            (
                spec(90.0, OuterCorner::Sharp),
                f64::NAN,
                "dx = NaN",
                "allowed",
            ),
            (
                spec(90.0, OuterCorner::Sharp),
                1e-9,
                "dx = 0.000000001",
                "allowed >= ",
            ),
        ];
        for (s, dx, head, allowed) in cases {
            let err = build_die(&s, dx).expect_err(head);
            let msg = err.to_string();
            assert!(msg.starts_with(head), "{msg:?} should start with {head:?}");
            assert!(msg.contains(allowed), "{msg:?} should contain {allowed:?}");
        }
    }

    /// Random valid specifications: every build succeeds and keeps the spacing, normal and
    /// layer-offset properties (small corner radii, relief kinks close to the arc, tiny Ψ).
    #[test]
    fn randomised_valid_specs() {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut rnd = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..400 {
            let phi = 60.0 + 90.0 * rnd();
            let outer = match case % 3 {
                0 => OuterCorner::Sharp,
                1 => OuterCorner::Arc {
                    psi_deg: (180.0 - phi) * rnd() * rnd(),
                },
                _ => OuterCorner::Radius {
                    radius: W * rnd() * rnd(),
                },
            };
            let dx = W / (4.0 + 8.0 * rnd());
            let mut s = spec(phi, outer);
            s.exit_relief_deg = if case % 5 == 0 { 0.0 } else { 10.0 * rnd() };
            s.exit_relief_start = if case % 2 == 0 { 0.0 } else { 0.03 * rnd() };
            s.wall_layers = 1 + (case % 9) as u32;
            let kinked = s.exit_relief_deg > 0.0 && s.exit_relief_start > 0.0;
            let alpha = if s.exit_relief_deg > 0.0 && !kinked {
                phi - s.exit_relief_deg
            } else {
                phi
            };
            let room = if kinked { s.exit_relief_start } else { 0.05 };
            s.inner_corner_radius = if case % 7 < 3 {
                0.0
            } else {
                room * (alpha.to_radians() / 2.0).tan() * rnd()
            };
            let ctx = format!("case {case}: {s:?} dx {dx}");
            let g = build_die(&s, dx).unwrap_or_else(|e| panic!("{ctx}: {e}"));
            for run in &g.runs {
                for pair in g.particles[run.range.clone()].windows(2) {
                    let d = pair[0].position.distance(pair[1].position);
                    assert!(d <= 1.05 * dx, "{ctx}: gap {d} in {run:?}");
                }
            }
            let layer0: Vec<&WallParticle> = g.particles.iter().filter(|p| p.layer == 0).collect();
            for (i, a) in layer0.iter().enumerate() {
                for b in &layer0[i + 1..] {
                    let d = a.position.distance(b.position);
                    assert!(d >= 0.5 * dx, "{ctx}: {d} between {a:?} and {b:?}");
                }
            }
            for p in &g.particles {
                let sd = g.signed_distance(p.position);
                assert!(
                    g.signed_distance(p.position + 0.5 * dx * p.normal) > sd,
                    "{ctx}"
                );
                let want = -f64::from(p.layer) * dx;
                assert!((sd - want).abs() < 1e-9, "{ctx}: {p:?} sd {sd}");
            }
        }
    }

    /// Requirement 7.
    #[test]
    fn paper_die_particle_count() {
        let s = DieSpec::paper();
        let dx = 0.25e-3;
        let g = build_die(&s, dx).unwrap();
        let w = s.channel_width;
        let inner = s.entry_length + s.exit_length / 3f64.to_radians().cos();
        let outer = (s.entry_length + w) + (s.exit_length + w);
        let want = (inner + outer) / dx;
        let got = g.particles.len() as f64;
        assert!((got / want - 1.0).abs() < 0.02, "{got} vs {want}");
        assert!(g.particles.iter().all(|p| p.layer == 0));
        // Drawing polylines match the wall lengths.
        let len = |pl: &Vec<DVec2>| pl.windows(2).map(|w| w[0].distance(w[1])).sum::<f64>();
        assert!((len(&g.walls[INNER_WALL]) - inner).abs() < 1e-12);
        assert!((len(&g.walls[OUTER_WALL]) - outer).abs() < 1e-12);
    }

    /// Serde: defaults, the enum forms, unknown fields rejected.
    #[test]
    fn spec_serde() {
        let text = "(channel_width: 0.01, crossing_angle_deg: 90, outer_corner: Arc(psi_deg: 20), \
                    entry_length: 0.06, exit_length: 0.06, wall_layers: 2)";
        let s: DieSpec = ron::from_str(text).unwrap();
        assert_eq!(s.exit_relief_deg, 3.0);
        assert_eq!(s.exit_relief_start, 0.0);
        assert_eq!(s.inner_corner_radius, 0.0);
        assert_eq!(s.outer_corner, OuterCorner::Arc { psi_deg: 20.0 });
        let back: DieSpec = ron::from_str(&ron::to_string(&s).unwrap()).unwrap();
        assert_eq!(back, s);
        let bad = text.replace("wall_layers: 2", "wall_layers: 2, colour: 3");
        assert!(ron::from_str::<DieSpec>(&bad).is_err());
        let bad = text.replace("Arc(psi_deg: 20)", "Arc(psi: 20)");
        assert!(ron::from_str::<DieSpec>(&bad).is_err());
        let sharp = text.replace("Arc(psi_deg: 20)", "Sharp");
        let s: DieSpec = ron::from_str(&sharp).unwrap();
        assert_eq!(s.outer_corner, OuterCorner::Sharp);
    }
}
