//! The die's specification ([`DieSpec`], read from a scene's `die`) and its validation:
//! every parameter is checked against its range, and the corner radii and angles against
//! the channel, before any geometry is built (the idiom of [`crate::error`]).

use super::{MAX_WALL_LAYERS, MAX_WALL_PARTICLES};
use crate::error::{Invalid, ensure, non_negative, positive};
use serde::{Deserialize, Serialize};

/// Smallest crossing angle Φ accepted, degrees.
const PHI_MIN_DEG: f64 = 60.0;
/// Largest crossing angle Φ accepted, degrees.
const PHI_MAX_DEG: f64 = 150.0;
/// Largest relief angle accepted, degrees.
const RELIEF_MAX_DEG: f64 = 10.0;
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

/// Rounds a length to the nanometre for messages.
pub(super) fn round_m(x: f64) -> f64 {
    (x * 1e9).round() / 1e9
}

/// Checks every parameter; NaN and infinities are rejected by the range checks. The fields
/// are named as in a scene (`die.channel_width`, `numerics.dx`).
pub(super) fn validate(spec: &DieSpec, dx: f64) -> Result<(), Invalid> {
    let w = spec.channel_width;
    positive("die.channel_width", w, "m")?;
    let phi = spec.crossing_angle_deg;
    ensure(
        (PHI_MIN_DEG..=PHI_MAX_DEG).contains(&phi),
        "die.crossing_angle_deg",
        phi,
        format!("allowed {PHI_MIN_DEG}..={PHI_MAX_DEG}"),
    )?;
    for (field, v) in [
        ("die.entry_length", spec.entry_length),
        ("die.exit_length", spec.exit_length),
    ] {
        ensure(
            v.is_finite() && v >= w,
            field,
            v,
            format!("allowed >= channel_width = {w} (m, finite)"),
        )?;
    }
    let relief = spec.exit_relief_deg;
    ensure(
        (0.0..=RELIEF_MAX_DEG).contains(&relief),
        "die.exit_relief_deg",
        relief,
        format!("allowed 0..={RELIEF_MAX_DEG}"),
    )?;
    let rs = spec.exit_relief_start;
    ensure(
        rs >= 0.0 && rs < spec.exit_length,
        "die.exit_relief_start",
        rs,
        format!("allowed 0 <= value < exit_length = {}", spec.exit_length),
    )?;
    ensure(
        (1..=MAX_WALL_LAYERS).contains(&spec.wall_layers),
        "die.wall_layers",
        spec.wall_layers,
        format!("allowed 1..={MAX_WALL_LAYERS}"),
    )?;
    check_spacing(spec, dx)?;
    check_outer_corner(spec)?;
    check_inner_corner(spec)
}

/// 0 < dx ≤ W/4 (at least four particles across the channel), and not so fine that the walls
/// would exceed [`MAX_WALL_PARTICLES`].
fn check_spacing(spec: &DieSpec, dx: f64) -> Result<(), Invalid> {
    let w = spec.channel_width;
    let dx_max = w / 4.0;
    ensure(
        dx > 0.0 && dx <= dx_max * (1.0 + 1e-12),
        "numerics.dx",
        dx,
        format!(
            "allowed 0 < dx <= die.channel_width/4 = {dx_max} (at least four particles across the channel)"
        ),
    )?;
    // Upper bound of the total wall length (outer walls reach at most ~1.8 W below y = 0).
    let layer_len = 2.0 * (spec.entry_length + spec.exit_length) + 4.0 * w;
    let min_dx = f64::from(spec.wall_layers) * layer_len / MAX_WALL_PARTICLES;
    ensure(
        dx >= min_dx,
        "numerics.dx",
        dx,
        format!("allowed >= {min_dx} (at most {MAX_WALL_PARTICLES} wall particles)"),
    )
}

/// Ψ within 0..=(180° − Φ), or the outer radius within 0..=W.
fn check_outer_corner(spec: &DieSpec) -> Result<(), Invalid> {
    let w = spec.channel_width;
    match spec.outer_corner {
        OuterCorner::Sharp => Ok(()),
        OuterCorner::Arc { psi_deg } => {
            let max = 180.0 - spec.crossing_angle_deg;
            let allowed = format!("allowed 0..=(180 - crossing_angle_deg) = {max}");
            let field = "die.outer_corner.psi_deg";
            ensure(
                psi_deg >= 0.0 && psi_deg.is_finite(),
                field,
                psi_deg,
                &allowed,
            )?;
            ensure(
                psi_deg <= max * (1.0 + 1e-12),
                field,
                psi_deg,
                format!("{allowed} (an outer arc cannot turn by more than the channels do)"),
            )
        }
        OuterCorner::Radius { radius } => {
            let allowed = format!("allowed 0..=channel_width = {w} (m)");
            let field = "die.outer_corner.radius";
            ensure(radius >= 0.0 && radius.is_finite(), field, radius, &allowed)?;
            ensure(
                radius <= w * (1.0 + 1e-12),
                field,
                radius,
                format!("{allowed} (a larger outer radius would make the channel narrower than W)"),
            )
        }
    }
}

/// The inner arc's tangent points lie on the straight inner walls.
fn check_inner_corner(spec: &DieSpec) -> Result<(), Invalid> {
    let ri = spec.inner_corner_radius;
    let field = "die.inner_corner_radius";
    non_negative(field, ri, "m")?;
    let (phi, relief, rs) = (
        spec.crossing_angle_deg,
        spec.exit_relief_deg,
        spec.exit_relief_start,
    );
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
    ensure(
        ri <= ri_max * (1.0 + 1e-12),
        field,
        ri,
        format!(
            "allowed 0..={} (m) (the arc's tangent points must lie on the straight inner walls, \
             within entry_length and before exit_relief_start / exit_length)",
            round_m(ri_max)
        ),
    )
}
