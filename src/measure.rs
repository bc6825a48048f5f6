//! Measurements a scene asks for (`measure:`), computed from the samples of a run and written
//! to `summary.json` → `measured`.

use crate::scene::{Measure, Quantity, Scene};
use crate::state::State;
use serde_json::{Map, Value, json};

/// Collects what the measurements need at every time-series sample.
pub struct Sampler {
    measures: Vec<Measure>,
    /// Column index of `time` and of each tracked coordinate needed, per measure.
    time_col: usize,
    cols: Vec<Option<usize>>,
    /// Per measure: sampled (t, value).
    data: Vec<Vec<(f64, f64)>>,
}

impl Sampler {
    /// A sampler for a scene whose series has columns `cols`.
    pub fn new(scene: &Scene, cols: &[(String, String)]) -> Self {
        let find = |n: &str| cols.iter().position(|(c, _)| c == n);
        let measures = scene.measure.clone();
        let cols_idx = measures
            .iter()
            .map(|m| match m {
                Measure::Period { point, axis, .. } | Measure::Amplitude { point, axis, .. } => {
                    let ax = if *axis == Quantity::X { "x" } else { "y" };
                    find(&format!("{point}_{ax}"))
                }
                Measure::RegionMean { .. } => None,
            })
            .collect();
        Self {
            time_col: find("time").unwrap_or(0),
            data: vec![Vec::new(); measures.len()],
            cols: cols_idx,
            measures,
        }
    }

    /// Records one sample (the series row and the particle state).
    pub fn sample(&mut self, row: &[f64], st: &State) {
        let t = row[self.time_col];
        for (k, m) in self.measures.iter().enumerate() {
            match m {
                Measure::Period { .. } | Measure::Amplitude { .. } => {
                    if let Some(c) = self.cols[k] {
                        self.data[k].push((t, row[c]));
                    }
                }
                Measure::RegionMean {
                    region,
                    quantity,
                    scale,
                    window,
                    ..
                } => {
                    if t < window.0 || t > window.1 {
                        continue;
                    }
                    let (mut sum, mut n) = (0.0, 0usize);
                    for i in 0..st.id.len() {
                        if st.valid[i] && region.contains(st.x[i].x, st.x[i].y) {
                            sum += st.get(*quantity, i);
                            n += 1;
                        }
                    }
                    if n > 0 {
                        self.data[k].push((t, scale * sum / n as f64));
                    }
                }
            }
        }
    }

    /// The samples taken so far, per measure (what a checkpoint keeps).
    pub fn samples(&self) -> &[Vec<(f64, f64)>] {
        &self.data
    }

    /// Continues from the samples of a checkpoint ([`Self::samples`] of the same scene).
    pub fn set_samples(&mut self, data: Vec<Vec<(f64, f64)>>) {
        if data.len() == self.data.len() {
            self.data = data;
        }
    }

    /// The measured values (null where the run did not give enough samples).
    pub fn finish(&self) -> Value {
        let mut out = Map::new();
        for (k, m) in self.measures.iter().enumerate() {
            let d = &self.data[k];
            let v = match m {
                Measure::Period { .. } => period(d).map(Value::from),
                Measure::Amplitude { .. } => amplitude(d).map(Value::from),
                Measure::RegionMean { .. } => (!d.is_empty())
                    .then(|| json!(d.iter().map(|x| x.1).sum::<f64>() / d.len() as f64)),
            };
            out.insert(m.name().to_string(), v.unwrap_or(Value::Null));
        }
        Value::Object(out)
    }
}

/// Times at which a sampled signal crosses its initial value (linear interpolation).
pub fn crossings(d: &[(f64, f64)]) -> Vec<f64> {
    let Some(&(_, y0)) = d.first() else {
        return vec![];
    };
    let mut out = Vec::new();
    // Start after the signal has left its initial value.
    let mut prev: Option<(f64, f64)> = None;
    for &(t, y) in d.iter().skip(1) {
        let s = y - y0;
        if let Some((tp, sp)) = prev
            && sp != 0.0
            && s != 0.0
            && (sp < 0.0) != (s < 0.0)
        {
            out.push(tp + (t - tp) * sp / (sp - s));
        }
        if s != 0.0 {
            prev = Some((t, s));
        }
    }
    out
}

/// Oscillation period from the crossings of the initial value: 2 × their mean spacing
/// (or 2 × the first crossing time when only one is seen).
pub fn period(d: &[(f64, f64)]) -> Option<f64> {
    let c = crossings(d);
    let t0 = d.first()?.0;
    match c.len() {
        0 => None,
        1 => Some(2.0 * (c[0] - t0)),
        n => Some(2.0 * (c[n - 1] - c[0]) / (n - 1) as f64),
    }
}

/// Half the peak-to-peak excursion over the first period (or all samples).
pub fn amplitude(d: &[(f64, f64)]) -> Option<f64> {
    let t0 = d.first()?.0;
    let end = period(d).map(|p| t0 + p).unwrap_or(f64::INFINITY);
    let (lo, hi) = d
        .iter()
        .filter(|(t, _)| *t <= end)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, y)| {
            (lo.min(*y), hi.max(*y))
        });
    Some(0.5 * (hi - lo))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn period_and_amplitude_of_a_sine() {
        let (t_true, a) = (0.25, 0.02);
        let d: Vec<(f64, f64)> = (0..2000)
            .map(|k| {
                let t = k as f64 * 3e-4;
                (t, 1.0 + a * (2.0 * std::f64::consts::PI * t / t_true).sin())
            })
            .collect();
        let p = period(&d).unwrap();
        assert!((p - t_true).abs() / t_true < 1e-4, "{p}");
        assert!((amplitude(&d).unwrap() - a).abs() / a < 1e-3);
    }
}
