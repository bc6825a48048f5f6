//! Cracks as results: the connected groups of invalid particles of the final state.
//!
//! Two invalid particles of one body belong to the same crack when their final positions
//! are within [`LINK_OVER_DX`]·dx (the lattice's diagonal neighbours, √2·dx, are linked; a
//! row of intact material between two bands keeps them apart). For each group:
//! - `particles`, and `length_m`: the extent of the group along its principal axis (the
//!   eigenvector of the largest eigenvalue of the positions' covariance; 0 for one particle);
//! - `angle_to_shear_plane_deg`: the angle between that axis and the die's shear plane (the
//!   segment from the inner to the outer corner), folded into [0°, 90°];
//! - `start`: where and when its first particle failed (the earliest invalidation event of the
//!   group): `x`, `y`, `time`, `distance_to_inner_corner`, and `at_free_surface` (the
//!   particle had a free surface within its kernel when it failed, see
//!   [`crate::systems::damage::InvalidationEvent::at_free_surface`]).
//!
//! Cracks are listed largest first (then by the time they started).

use crate::die::DieGeometry;
use crate::systems::damage::InvalidationEvent;
use glam::DVec2;
use serde::Serialize;

/// Linking distance of two invalid particles of one crack, in particle spacings.
pub const LINK_OVER_DX: f64 = 1.5;

/// Where and when a crack started.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CrackStart {
    /// Position of its first failure, m.
    pub x: f64,
    /// Position of its first failure, m.
    pub y: f64,
    /// Time of its first failure, s.
    pub time: f64,
    /// Distance of that position to the die's inner corner, m (None without a die).
    pub distance_to_inner_corner: Option<f64>,
    /// The first failure had a free surface within its kernel.
    pub at_free_surface: bool,
}

/// One connected group of invalid particles.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Crack {
    /// Body name.
    pub body: String,
    /// Number of invalid particles in it.
    pub particles: usize,
    /// Extent along its principal axis, m.
    pub length_m: f64,
    /// Angle between its principal axis and the shear plane, degrees in [0, 90] (None without
    /// a die, or for a single particle).
    pub angle_to_shear_plane_deg: Option<f64>,
    /// Its first failure (None if no invalidation event names one of its particles).
    pub start: Option<CrackStart>,
}

fn find(parent: &mut [usize], mut a: usize) -> usize {
    while parent[a] != a {
        parent[a] = parent[parent[a]];
        a = parent[a];
    }
    a
}

#[allow(clippy::too_many_arguments)]
/// The cracks of a final state given in particle-id order (`id`, `body`, `x`, `valid`), with
/// the run's invalidation events and body names.
pub fn find_cracks(
    id: &[u32],
    body: &[u16],
    x: &[DVec2],
    valid: &[bool],
    events: &[InvalidationEvent],
    body_names: &[String],
    die: Option<&DieGeometry>,
    dx: f64,
) -> Vec<Crack> {
    let inv: Vec<usize> = (0..id.len()).filter(|&i| !valid[i]).collect();
    let n = inv.len();
    let mut parent: Vec<usize> = (0..n).collect();
    let link2 = (LINK_OVER_DX * dx).powi(2);
    // Grid of cells of the linking distance: each pair is tested from its lower cell row.
    let cell = LINK_OVER_DX * dx;
    let key = |p: DVec2| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64);
    let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = Default::default();
    for (k, &i) in inv.iter().enumerate() {
        if x[i].is_finite() {
            grid.entry(key(x[i])).or_default().push(k);
        }
    }
    for (k, &i) in inv.iter().enumerate() {
        if !x[i].is_finite() {
            continue;
        }
        let (cx, cy) = key(x[i]);
        for ox in -1..=1 {
            for oy in -1..=1 {
                let Some(cands) = grid.get(&(cx + ox, cy + oy)) else {
                    continue;
                };
                for &l in cands {
                    let j = inv[l];
                    if l > k && body[i] == body[j] && (x[i] - x[j]).length_squared() <= link2 {
                        let (a, b) = (find(&mut parent, k), find(&mut parent, l));
                        if a != b {
                            parent[a.max(b)] = a.min(b);
                        }
                    }
                }
            }
        }
    }
    let mut groups: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for (k, &i) in inv.iter().enumerate() {
        let r = find(&mut parent, k);
        groups.entry(r).or_default().push(i);
    }
    // First event of each particle id.
    let mut first: std::collections::HashMap<u32, &InvalidationEvent> = Default::default();
    for e in events {
        first.entry(e.particle).or_insert(e);
    }
    let plane = die.map(|d| {
        let (a, b) = d.shear_plane();
        (b - a).normalize()
    });
    let mut cracks: Vec<(Crack, f64)> = groups
        .into_values()
        .map(|members| {
            let pts: Vec<DVec2> = members
                .iter()
                .map(|&i| x[i])
                .filter(|p| p.is_finite())
                .collect();
            let (axis, length) = principal_extent(&pts);
            let angle = match (plane, axis) {
                (Some(pl), Some(ax)) => {
                    let c = ax.dot(pl).abs().min(1.0);
                    Some(c.acos().to_degrees())
                }
                _ => None,
            };
            let start = members
                .iter()
                .filter_map(|&i| first.get(&id[i]).copied())
                .min_by(|a, b| (a.step, a.particle).cmp(&(b.step, b.particle)));
            let t0 = start.map_or(f64::INFINITY, |e| e.time);
            (
                Crack {
                    body: body_names
                        .get(body[members[0]] as usize)
                        .cloned()
                        .unwrap_or_default(),
                    particles: members.len(),
                    length_m: length,
                    angle_to_shear_plane_deg: angle,
                    start: start.map(|e| CrackStart {
                        x: e.x.x,
                        y: e.x.y,
                        time: e.time,
                        distance_to_inner_corner: die.map(|d| d.distance_to_inner_corner(e.x)),
                        at_free_surface: e.at_free_surface,
                    }),
                },
                t0,
            )
        })
        .collect();
    cracks.sort_by(|a, b| b.0.particles.cmp(&a.0.particles).then(a.1.total_cmp(&b.1)));
    cracks.into_iter().map(|(c, _)| c).collect()
}

/// The principal axis of a set of points (None for fewer than two distinct points) and their
/// extent along it.
fn principal_extent(pts: &[DVec2]) -> (Option<DVec2>, f64) {
    if pts.len() < 2 {
        return (None, 0.0);
    }
    let m = pts.iter().copied().sum::<DVec2>() / pts.len() as f64;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in pts {
        let d = *p - m;
        sxx += d.x * d.x;
        syy += d.y * d.y;
        sxy += d.x * d.y;
    }
    if sxx + syy <= 0.0 {
        return (None, 0.0);
    }
    // Angle of the major axis of the covariance.
    let th = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let axis = DVec2::new(th.cos(), th.sin());
    let (lo, hi) = pts
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            let s = (*p - m).dot(axis);
            (lo.min(s), hi.max(s))
        });
    (Some(axis), hi - lo)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(particle: u32, step: u64, x: DVec2, surface: bool) -> InvalidationEvent {
        InvalidationEvent {
            particle,
            body: 0,
            step,
            time: step as f64 * 1e-6,
            x,
            eta: 0.0,
            eps_p: 0.0,
            eps_f: 0.0,
            cause: crate::systems::damage::InvalidationCause::Damage,
            at_free_surface: surface,
        }
    }

    /// Two separate lines of invalid particles, one at 45° and one along x, give two cracks
    /// with their lengths and their angles to a 45° shear plane.
    #[test]
    fn two_lines_are_two_cracks_with_length_and_angle() {
        let dx = 1e-3;
        let mut x = Vec::new();
        // 5 particles along (1, 1)/√2 from the origin, spaced dx.
        for k in 0..5 {
            x.push(DVec2::splat(k as f64 * dx / 2f64.sqrt()));
        }
        // 4 particles along x, 10 dx away.
        for k in 0..4 {
            x.push(DVec2::new(k as f64 * dx, 10.0 * dx));
        }
        // One valid particle between the two.
        x.push(DVec2::new(0.0, 5.0 * dx));
        let n = x.len();
        let id: Vec<u32> = (0..n as u32).collect();
        let body = vec![0u16; n];
        let mut valid = vec![false; n];
        valid[n - 1] = true;
        let events = vec![
            ev(2, 10, x[2], true),
            ev(7, 5, x[7], false),
            ev(0, 12, x[0], false),
        ];
        let names = vec!["billet".to_string()];
        let c = find_cracks(&id, &body, &x, &valid, &events, &names, None, dx);
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].particles, 5);
        assert!(
            (c[0].length_m - 4.0 * dx).abs() < 1e-12,
            "{}",
            c[0].length_m
        );
        assert_eq!(c[0].start.as_ref().map(|s| s.at_free_surface), Some(true));
        assert_eq!(c[1].particles, 4);
        assert!((c[1].length_m - 3.0 * dx).abs() < 1e-12);
        assert_eq!(c[1].start.as_ref().map(|s| s.time), Some(5.0 * 1e-6));
        // Angles against a 45° plane: 0° and 45°.
        let (axis0, _) = principal_extent(&x[0..5]);
        let (axis1, _) = principal_extent(&x[5..9]);
        let pl = DVec2::new(-1.0, -1.0).normalize();
        assert!(axis0.unwrap().dot(pl).abs() > 1.0 - 1e-12);
        assert!((axis1.unwrap().dot(pl).abs().acos().to_degrees() - 45.0).abs() < 1e-9);
    }
}
