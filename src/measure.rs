//! Measurements a scene asks for (`measure:`), computed from the samples of a run and written
//! to `summary.json` → `measured`.

use crate::die::DieGeometry;
use crate::scene::{Measure, Quantity, Scene};
use crate::state::State;
use glam::DVec2;
use serde_json::{Map, Value, json};

/// Collects what the measurements need at every time-series sample.
pub struct Sampler {
    measures: Vec<Measure>,
    /// Column index of `time` and of each tracked coordinate needed, per measure.
    time_col: usize,
    cols: Vec<Option<usize>>,
    /// Per measure: sampled (t, value).
    data: Vec<Vec<(f64, f64)>>,
    /// The die's shear plane (inner corner, outer corner), when there is a die.
    plane: Option<(DVec2, DVec2)>,
    /// Bodies of the scene.
    bodies: usize,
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
                Measure::RegionMean { .. }
                | Measure::ExitSection { .. }
                | Measure::ShearPlane { .. } => None,
            })
            .collect();
        let plane = scene
            .die
            .as_ref()
            .and_then(|d| crate::die::build_die(d, scene.numerics.dx).ok())
            .map(|g| g.shear_plane());
        Self {
            plane,
            bodies: scene.bodies.len(),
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
                Measure::ExitSection { .. } => {}
                Measure::ShearPlane {
                    window, half_width, ..
                } => {
                    if t < window.0 || t > window.1 {
                        continue;
                    }
                    if let Some((a, b)) = self.plane {
                        // One sample: per body (σ_m, η, σ₁/σ_eq, σ_eq, count), all at t.
                        for q in shear_plane_sample(st, a, b, *half_width, self.bodies) {
                            self.data[k].extend(q.iter().map(|v| (t, *v)));
                        }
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

    /// The measured values (null where the run did not give enough samples); `end` is the
    /// final state with the scene's body names and its die, for the measures of the final
    /// state.
    pub fn finish(&self, end: Option<(&State, &[String], &DieGeometry)>) -> Value {
        let mut out = Map::new();
        for (k, m) in self.measures.iter().enumerate() {
            let d = &self.data[k];
            let v = match m {
                Measure::Period { .. } => period(d).map(Value::from),
                Measure::Amplitude { .. } => amplitude(d).map(Value::from),
                Measure::RegionMean { .. } => (!d.is_empty())
                    .then(|| json!(d.iter().map(|x| x.1).sum::<f64>() / d.len() as f64)),
                Measure::ShearPlane { .. } => shear_plane_finish(d, end.map(|e| e.1)),
                Measure::ExitSection {
                    body,
                    quantity,
                    behind_head,
                    ..
                } => end.and_then(|(st, names, die)| {
                    let b = names.iter().position(|n| n == body)? as u16;
                    exit_section(st, die, b, *quantity, *behind_head)
                }),
            };
            out.insert(m.name().to_string(), v.unwrap_or(Value::Null));
        }
        Value::Object(out)
    }
}

/// Order statistics of a sample: median, p90, p99 (nearest rank on the sorted values), max
/// and count; null when empty.
pub fn order_stats(mut v: Vec<f64>) -> Value {
    if v.is_empty() {
        return json!({ "n": 0, "median": null, "p90": null, "p99": null, "max": null });
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| {
        let r = (p * (v.len() - 1) as f64).round() as usize;
        v[r.min(v.len() - 1)]
    };
    json!({ "n": v.len(), "median": q(0.5), "p90": q(0.9), "p99": q(0.99), "max": v[v.len() - 1] })
}

/// [`Measure::ExitSection`]: `quantity` of body `b`'s valid particles in the exit channel
/// between `behind.0` and `behind.1` behind the head, by thirds of the section (lateral
/// distance u from the inner wall: inner u < W/3, middle, floor u > 2W/3) and all.
pub fn exit_section(
    st: &State,
    die: &DieGeometry,
    b: u16,
    quantity: Quantity,
    behind: (f64, f64),
) -> Option<Value> {
    let w = die.spec.channel_width;
    let (c, e) = (die.inner_corner, die.exit_dir);
    // Toward the material from the exit channel's inner wall.
    let n = DVec2::new(e.y, -e.x);
    let at = |i: usize| {
        let r = st.x[i] - c;
        (r.dot(e), r.dot(n))
    };
    let inside: Vec<usize> = (0..st.id.len())
        .filter(|&i| st.valid[i] && st.body[i] == b)
        .filter(|&i| {
            let (s, u) = at(i);
            s > 0.0 && (0.0..=w).contains(&u)
        })
        .collect();
    let head = inside
        .iter()
        .map(|&i| at(i).0)
        .fold(f64::NEG_INFINITY, f64::max);
    if !head.is_finite() {
        return None;
    }
    let mut thirds: [Vec<f64>; 3] = Default::default();
    for &i in &inside {
        let (s, u) = at(i);
        if s < head - behind.1 || s > head - behind.0 {
            continue;
        }
        let k = ((3.0 * u / w) as usize).min(2);
        thirds[k].push(st.get(quantity, i));
    }
    let all: Vec<f64> = thirds.iter().flatten().copied().collect();
    let [inner, middle, floor] = thirds;
    Some(json!({
        "head_m": head,
        "floor": order_stats(floor),
        "middle": order_stats(middle),
        "inner": order_stats(inner),
        "all": order_stats(all),
    }))
}

/// Values per body and sample of [`Measure::ShearPlane`]: σ_m, η, σ₁/σ_eq, σ_eq, count.
const PLANE_Q: usize = 5;

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// One sample of [`Measure::ShearPlane`]: per body, the medians of σ_m, η, σ₁/σ_eq and σ_eq
/// over its valid particles within `hw` of the segment a–b (projected inside it), and their
/// count (NaN medians for a body with none).
fn shear_plane_sample(
    st: &State,
    a: DVec2,
    b: DVec2,
    hw: f64,
    bodies: usize,
) -> Vec<[f64; PLANE_Q]> {
    let (d, len) = ((b - a).normalize(), (b - a).length());
    let mut vals: Vec<[Vec<f64>; 4]> = (0..bodies).map(|_| Default::default()).collect();
    for i in 0..st.id.len() {
        let r = st.x[i] - a;
        let s = r.dot(d);
        if !st.valid[i] || !(0.0..=len).contains(&s) || (r - s * d).length() > hw {
            continue;
        }
        let Some(v) = vals.get_mut(st.body[i] as usize) else {
            continue;
        };
        let ss = crate::materials::StressState::of(st.p[i], &st.tau[i], st.seq[i], 1.0);
        v[0].push(-st.p[i]);
        v[1].push(ss.eta);
        v[2].push(ss.s1_ratio);
        v[3].push(st.seq[i]);
    }
    vals.into_iter()
        .map(|[sm, eta, s1, seq]| {
            let n = sm.len() as f64;
            [median(sm), median(eta), median(s1), median(seq), n]
        })
        .collect()
}

/// [`Measure::ShearPlane`] from its samples: per body the means over the samples of the
/// medians, and the force balance's σ_m with its ratio to each body's measured σ_m.
fn shear_plane_finish(d: &[(f64, f64)], names: Option<&[String]>) -> Option<Value> {
    let names = names?;
    let per = names.len() * PLANE_Q;
    if d.is_empty() || per == 0 || !d.len().is_multiple_of(per) {
        return None;
    }
    let samples: Vec<&[(f64, f64)]> = d.chunks(per).collect();
    let mut bodies = Map::new();
    let mut balance = Vec::new();
    for s in &samples {
        let (mut num, mut count) = (0.0, 0.0);
        for b in 0..names.len() {
            let q = &s[b * PLANE_Q..(b + 1) * PLANE_Q];
            if q[4].1 > 0.0 {
                num += q[4].1 * q[3].1 / 3f64.sqrt();
                count += q[4].1;
            }
        }
        if count > 0.0 {
            balance.push(-num / count);
        }
    }
    let mean = |v: &[f64]| {
        let v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let bal = mean(&balance);
    for (b, name) in names.iter().enumerate() {
        let col = |k: usize| -> Vec<f64> {
            samples
                .iter()
                .filter(|s| s[b * PLANE_Q + 4].1 > 0.0)
                .map(|s| s[b * PLANE_Q + k].1)
                .collect()
        };
        let Some(sm) = mean(&col(0)) else {
            continue;
        };
        bodies.insert(
            name.clone(),
            json!({
                "sigma_m_pa": sm,
                "eta": mean(&col(1)),
                "s1_ratio": mean(&col(2)),
                "seq_pa": mean(&col(3)),
                "particles": mean(&col(4)),
                "sigma_m_over_balance": bal.map(|b| sm / b),
            }),
        );
    }
    Some(json!({
        "samples": samples.len(),
        "balance_sigma_m_pa": bal,
        "bodies": bodies,
    }))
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

    #[test]
    fn order_stats_take_nearest_ranks() {
        let v = order_stats((1..=101).map(f64::from).collect());
        assert_eq!(v["n"], 101);
        assert_eq!(v["median"], 51.0);
        assert_eq!(v["p90"], 91.0);
        assert_eq!(v["p99"], 100.0);
        assert_eq!(v["max"], 101.0);
        assert!(order_stats(vec![])["median"].is_null());
    }

    /// A lattice filling the exit channel of the paper's die from 0 to 20 mm, its damage
    /// equal to the lateral distance from the inner wall: each third holds its own values,
    /// and the window 4.1–10.1 mm behind the head keeps 12 of the 40 columns.
    #[test]
    fn exit_section_takes_the_window_behind_the_head_by_thirds() {
        let die = crate::die::build_die(&crate::die::DieSpec::paper(), 0.0005).expect("die");
        let w = die.spec.channel_width;
        let mut st = State::default();
        let (nx, ny) = (40, 20);
        for i in 0..nx {
            for j in 0..ny {
                let p = DVec2::new((i as f64 + 0.5) * 0.0005, -(j as f64 + 0.5) * 0.0005);
                st.id.push(st.id.len() as u32);
                st.body.push(0);
                st.x.push(p);
                st.valid.push(true);
                st.damage.push(-p.y / w);
            }
        }
        let v = exit_section(&st, &die, 0, Quantity::Damage, (0.0041, 0.0101)).expect("stats");
        assert!((v["head_m"].as_f64().unwrap() - 0.01975).abs() < 1e-12);
        assert_eq!(v["all"]["n"], 12 * ny);
        for (third, lo, hi) in [
            ("inner", 0.0, 1.0 / 3.0),
            ("middle", 1.0 / 3.0, 2.0 / 3.0),
            ("floor", 2.0 / 3.0, 1.0),
        ] {
            let m = v[third]["median"].as_f64().unwrap();
            assert!(m > lo && m < hi, "{third}: median {m}");
        }
    }

    /// Two bodies on the shear plane of the paper's die, each in a uniform plastic state of
    /// its own, and one particle off the band: the medians are each body's state, the
    /// balance −Σ f_b σ_eq,b/√3 weights the bodies by their particles on the plane.
    #[test]
    fn shear_plane_gives_each_body_its_state_and_the_force_balance() {
        let (a, b) = (DVec2::ZERO, DVec2::new(-0.01, -0.01));
        let mut st = State::default();
        // Pure shear τ_xy = k on a pressure k: σ_m = −k, η = −1/√3, σ₁ = 0.
        let state = |k: f64| (k, [0.0, 0.0, 0.0, k]);
        let mut add = |p: DVec2, body: u16, k: f64| {
            let (pr, tau) = state(k);
            st.id.push(st.id.len() as u32);
            st.body.push(body);
            st.x.push(p);
            st.valid.push(true);
            st.p.push(pr);
            st.tau.push(tau);
            st.seq.push(3f64.sqrt() * k);
        };
        for i in 0..8 {
            add(b * (i as f64 + 0.5) / 10.0, 0, 50.0e6);
        }
        for i in 8..10 {
            add(b * (i as f64 + 0.5) / 10.0, 1, 200.0e6);
        }
        add(DVec2::new(-0.002, -0.008), 1, 1.0e9);
        let mut d = Vec::new();
        for t in [0.0, 1.0] {
            for q in shear_plane_sample(&st, a, b, 0.001, 2) {
                d.extend(q.iter().map(|v| (t, *v)));
            }
        }
        let names = ["core".to_string(), "can".to_string()];
        let v = shear_plane_finish(&d, Some(&names)).expect("measured");
        let core = &v["bodies"]["core"];
        assert!((core["sigma_m_pa"].as_f64().unwrap() + 50.0e6).abs() < 1.0);
        assert!((core["eta"].as_f64().unwrap() + 1.0 / 3f64.sqrt()).abs() < 1e-12);
        assert!(core["s1_ratio"].as_f64().unwrap().abs() < 1e-12);
        assert_eq!(v["bodies"]["can"]["particles"], 2.0);
        let bal = -(0.8 * 50.0e6 + 0.2 * 200.0e6);
        assert!((v["balance_sigma_m_pa"].as_f64().unwrap() - bal).abs() < 1.0);
    }
}
