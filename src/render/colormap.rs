//! Colour maps: turbo (sequential, the default for strain, damage and stresses), viridis
//! (sequential, perceptually uniform), cool–warm (diverging, for signed fields such as the
//! pressure) and a ten-colour categorical palette (bodies, materials).

/// An RGB colour.
pub type Rgb = (u8, u8, u8);

/// A colour map by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColorMap {
    /// Google's turbo (Mikhailov 2019), polynomial fit.
    Turbo,
    /// matplotlib's viridis.
    Viridis,
    /// Moreland's cool–warm diverging map.
    CoolWarm,
    /// Black to white.
    Gray,
}

/// The names [`ColorMap::parse`] accepts.
pub const COLOR_MAPS: &[&str] = &["turbo", "viridis", "coolwarm", "gray"];

const VIRIDIS: [Rgb; 9] = [
    (68, 1, 84),
    (71, 44, 122),
    (59, 81, 139),
    (44, 113, 142),
    (33, 144, 141),
    (39, 173, 129),
    (92, 200, 99),
    (170, 220, 50),
    (253, 231, 37),
];

const COOLWARM: [Rgb; 9] = [
    (59, 76, 192),
    (98, 130, 234),
    (141, 176, 254),
    (184, 208, 249),
    (221, 221, 221),
    (245, 196, 173),
    (244, 154, 123),
    (222, 96, 77),
    (180, 4, 38),
];

/// Ten distinct colours for classes (matplotlib's tab10).
pub const CATEGORICAL: [Rgb; 10] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
];

fn lerp_table(t: &[Rgb], x: f64) -> Rgb {
    let n = t.len() - 1;
    let s = x.clamp(0.0, 1.0) * n as f64;
    let k = (s.floor() as usize).min(n - 1);
    let f = s - k as f64;
    let m = |a: u8, b: u8| (a as f64 + f * (b as f64 - a as f64)).round() as u8;
    (
        m(t[k].0, t[k + 1].0),
        m(t[k].1, t[k + 1].1),
        m(t[k].2, t[k + 1].2),
    )
}

impl ColorMap {
    /// Parses a name from [`COLOR_MAPS`].
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "turbo" => ColorMap::Turbo,
            "viridis" => ColorMap::Viridis,
            "coolwarm" => ColorMap::CoolWarm,
            "gray" | "grey" => ColorMap::Gray,
            _ => return None,
        })
    }

    /// The colour at `x` ∈ [0, 1] (clamped).
    pub fn at(self, x: f64) -> Rgb {
        let x = if x.is_finite() {
            x.clamp(0.0, 1.0)
        } else {
            0.0
        };
        match self {
            ColorMap::Turbo => {
                let r = 0.135_721_38
                    + x * (4.615_392_6
                        + x * (-42.660_322_58
                            + x * (132.131_082_34 + x * (-152.942_393_96 + x * 59.286_379_43))));
                let g = 0.091_402_61
                    + x * (2.194_188_39
                        + x * (4.842_966_58
                            + x * (-14.185_033_33 + x * (4.277_298_57 + x * 2.829_566_04))));
                let b = 0.106_673_3
                    + x * (12.641_946_08
                        + x * (-60.582_048_36
                            + x * (110.362_767_71 + x * (-89.903_109_12 + x * 27.348_249_73))));
                let c = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
                (c(r), c(g), c(b))
            }
            ColorMap::Viridis => lerp_table(&VIRIDIS, x),
            ColorMap::CoolWarm => lerp_table(&COOLWARM, x),
            ColorMap::Gray => {
                let v = (x * 255.0).round() as u8;
                (v, v, v)
            }
        }
    }
}

/// "Nice" tick values covering [lo, hi], about `n` of them.
pub fn nice_ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite()) || hi <= lo {
        return vec![lo];
    }
    let raw = (hi - lo) / n.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() * step;
    let mut v = Vec::new();
    let mut k = 0;
    loop {
        let t = first + k as f64 * step;
        if t > hi + step * 1e-9 {
            break;
        }
        v.push(if t.abs() < step * 1e-9 { 0.0 } else { t });
        k += 1;
        if k > 100 {
            break;
        }
    }
    v
}

/// Formats a tick value with as many decimals as the tick spacing needs.
pub fn format_tick(v: f64, step: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        return format!("{v:.1e}");
    }
    let decimals = if step > 0.0 && step.is_finite() {
        (-step.log10().floor()).max(0.0) as usize + usize::from(is_half(step))
    } else {
        2
    };
    format!("{v:.decimals$}").replace('-', "−")
}

/// An axis label: the value rounded to 6 significant figures, without trailing zeros, with
/// a true minus sign.
pub fn axis_label(v: &f64) -> String {
    let v = *v;
    if v == 0.0 || !v.is_finite() {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-4..1e6).contains(&a) {
        return format!("{v:.2e}").replace('-', "−");
    }
    let decimals = (5 - a.log10().floor() as i32).clamp(0, 10) as usize;
    let s = format!("{v:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    s.replace('-', "−")
}

/// Whether the step is 2.5·10^k (one more decimal than its magnitude).
fn is_half(step: f64) -> bool {
    let m = step / 10f64.powf(step.log10().floor());
    (m - 2.5).abs() < 1e-6
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ends_of_the_maps() {
        assert_eq!(ColorMap::Viridis.at(0.0), (68, 1, 84));
        assert_eq!(ColorMap::Viridis.at(1.0), (253, 231, 37));
        assert_eq!(ColorMap::CoolWarm.at(0.5), (221, 221, 221));
        let (r, g, b) = ColorMap::Turbo.at(0.0);
        assert!(r < 60 && g < 40 && b < 80, "{r} {g} {b}");
        let (r, _, b) = ColorMap::Turbo.at(1.0);
        assert!(r > 100 && b < 20);
    }

    #[test]
    fn ticks_are_nice() {
        let t = nice_ticks(0.0, 1.0, 5);
        let want = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0];
        assert_eq!(t.len(), want.len(), "{t:?}");
        for (a, b) in t.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{t:?}");
        }
        // A symmetric range: 0 is a tick, the ticks are symmetric, inside the range, spaced by
        // a step of the 1–2–2.5–5 family (620/6 = 103 → 200).
        let t = nice_ticks(-310.0, 310.0, 6);
        assert_eq!(t, vec![-200.0, 0.0, 200.0], "{t:?}");
        assert_eq!(format_tick(0.25, 0.25), "0.25");
        assert_eq!(format_tick(-100.0, 100.0), "−100");
        assert_eq!(axis_label(&-10.0), "−10");
        assert_eq!(axis_label(&0.30000000000000004), "0.3");
        assert_eq!(axis_label(&12000.0), "12000");
    }
}
