//! The one validation idiom of scenes, materials and dies.
//!
//! A check returns `Result<(), Invalid>`: an [`Invalid`] names the field (its dotted path in
//! the scene), the value found and what is allowed. The checks are written with [`ensure`],
//! [`range`], [`positive`] and [`non_negative`] and chained with `?`; the scene loader adds
//! the file and the line once, turning the first refusal into
//! [`crate::scene::SceneError::Invalid`] (`file:line: field = value: what is allowed`).

use std::fmt::Display;

/// A value a check refuses.
#[derive(thiserror::Error, Debug, Clone, PartialEq)]
#[error("{field} = {value}: {allowed}")]
pub struct Invalid {
    /// Dotted path of the field (`numerics.dx`, `die.channel_width`, `damage.d1`).
    pub field: String,
    /// The value found, as the user would write it.
    pub value: String,
    /// What is allowed, in words (`allowed (0, 1]`, `a unique body name`).
    pub allowed: String,
}

impl Invalid {
    /// The refusal of `value` at `field`.
    pub fn new(field: impl Into<String>, value: impl Display, allowed: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    /// The same refusal with the field under `prefix` (`materials.mg` + `density`).
    pub fn under(mut self, prefix: &str) -> Self {
        self.field = format!("{prefix}.{}", self.field);
        self
    }
}

/// `Ok` where `ok` holds, else the refusal of `value` at `field`.
pub fn ensure(
    ok: bool,
    field: &str,
    value: impl Display,
    allowed: impl Into<String>,
) -> Result<(), Invalid> {
    if ok {
        Ok(())
    } else {
        Err(Invalid::new(field, value, allowed))
    }
}

/// A finite `v` in `[lo, hi]` (`(lo, hi]` unless `incl_lo`); the refusal reads
/// `allowed [lo, hi]`.
pub fn range(field: &str, v: f64, lo: f64, hi: f64, incl_lo: bool) -> Result<(), Invalid> {
    let ok_lo = if incl_lo { v >= lo } else { v > lo };
    let b = if incl_lo { "[" } else { "(" };
    ensure(
        v.is_finite() && ok_lo && v <= hi,
        field,
        v,
        format!("allowed {b}{lo}, {hi}]"),
    )
}

/// A finite `v > 0`; `unit` is named in the refusal (`kg/m³`, or `""`).
pub fn positive(field: &str, v: f64, unit: &str) -> Result<(), Invalid> {
    ensure(v > 0.0 && v.is_finite(), field, v, allowed("> 0", unit))
}

/// A finite `v ≥ 0`; `unit` is named in the refusal.
pub fn non_negative(field: &str, v: f64, unit: &str) -> Result<(), Invalid> {
    ensure(v >= 0.0 && v.is_finite(), field, v, allowed("≥ 0", unit))
}

fn allowed(what: &str, unit: &str) -> String {
    if unit.is_empty() {
        format!("allowed finite and {what}")
    } else {
        format!("allowed finite and {what} ({unit})")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_field_value_and_allowed() {
        let e = range("numerics.cfl", 2.0, 0.0, 1.0, false).unwrap_err();
        assert_eq!(e.to_string(), "numerics.cfl = 2: allowed (0, 1]");
        let e = positive("density", f64::NAN, "kg/m³").unwrap_err();
        assert_eq!(
            e.to_string(),
            "density = NaN: allowed finite and > 0 (kg/m³)"
        );
        let e = non_negative("a", -1.0, "")
            .unwrap_err()
            .under("materials.fe");
        assert_eq!(e.to_string(), "materials.fe.a = -1: allowed finite and ≥ 0");
        assert!(range("x", f64::INFINITY, 0.0, f64::INFINITY, true).is_err());
        assert!(range("x", 0.0, 0.0, 1.0, true).is_ok());
        assert!(ensure(true, "x", 1, "anything").is_ok());
    }
}
