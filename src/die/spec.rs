//! The die's specification ([`DieSpec`], read from a scene's `die`) and its validation:
//! every parameter is checked against its range, and the corner radii and angles against
//! the channel, before any geometry is built.

use super::{MAX_WALL_LAYERS, MAX_WALL_PARTICLES};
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

pub(super) fn out_of_range(field: &'static str, value: f64, allowed: String) -> DieError {
    DieError::OutOfRange {
        field,
        value,
        allowed,
    }
}

/// Rounds a length to the nanometre for messages.
pub(super) fn round_m(x: f64) -> f64 {
    (x * 1e9).round() / 1e9
}

/// Checks every parameter; NaN and infinities are rejected by the range checks.
pub(super) fn validate(spec: &DieSpec, dx: f64) -> Result<(), DieError> {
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
