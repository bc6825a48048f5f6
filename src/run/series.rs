//! One row of the time series (`series.parquet`) as named fields: the clock, the energies in
//! total and per body, the force on and travel of every boundary, and the tracked points.
//! [`columns`] names the columns in the order [`Sample::row`] flattens the fields, both from
//! the same per-group tables, so a reader of a sample uses a field, not a column index.

use crate::resources::{Bodies, Boundaries, MaterialTable, SimClock};
use crate::scene::Quantity;
use crate::setup::Tracked;
use crate::state::State;
use bevy_ecs::world::World;

/// The totals of one body.
#[derive(Clone, Copy, Debug, Default)]
pub struct BodySample {
    /// Σ ½ m v², J/m.
    pub kinetic_energy: f64,
    /// Σ m e, J/m.
    pub internal_energy: f64,
    /// Σ (m/ρ)(τ:τ/4G + P²/2K) over the valid particles, J/m.
    pub elastic_energy: f64,
    /// Largest ε_p.
    pub max_eq_strain: f64,
    /// Invalid particles (a count, stored as f64 like every series column).
    pub invalid: f64,
}

/// Column suffixes and units of [`BodySample`], in [`BodySample::values`] order.
const BODY_COLUMNS: [(&str, &str); 5] = [
    ("kinetic_energy", "J/m"),
    ("internal_energy", "J/m"),
    ("elastic_energy", "J/m"),
    ("max_eq_strain", "1"),
    ("invalid", "1"),
];

impl BodySample {
    fn values(&self) -> [f64; 5] {
        [
            self.kinetic_energy,
            self.internal_energy,
            self.elastic_energy,
            self.max_eq_strain,
            self.invalid,
        ]
    }
}

/// The force of the material on one boundary and the boundary's travel.
#[derive(Clone, Copy, Debug, Default)]
pub struct BoundarySample {
    /// Force x, N/m.
    pub fx: f64,
    /// Force y, N/m.
    pub fy: f64,
    /// |displacement|, m.
    pub displacement: f64,
}

const BOUNDARY_COLUMNS: [(&str, &str); 3] = [("fx", "N/m"), ("fy", "N/m"), ("displacement", "m")];

/// One tracked particle (`output.track`).
#[derive(Clone, Copy, Debug, Default)]
pub struct TrackedSample {
    /// Position x, m.
    pub x: f64,
    /// Position y, m.
    pub y: f64,
    /// Velocity x, m/s.
    pub vx: f64,
    /// Velocity y, m/s.
    pub vy: f64,
    /// σ_xx, Pa.
    pub sxx: f64,
    /// σ_yy, Pa.
    pub syy: f64,
    /// ε_p.
    pub eq_strain: f64,
}

const TRACKED_COLUMNS: [(&str, &str); 7] = [
    ("x", "m"),
    ("y", "m"),
    ("vx", "m/s"),
    ("vy", "m/s"),
    ("sxx", "Pa"),
    ("syy", "Pa"),
    ("eq_strain", "1"),
];

impl TrackedSample {
    fn values(&self) -> [f64; 7] {
        [
            self.x,
            self.y,
            self.vx,
            self.vy,
            self.sxx,
            self.syy,
            self.eq_strain,
        ]
    }
}

/// One series row.
#[derive(Clone, Debug, Default)]
pub struct Sample {
    /// Simulated time, s.
    pub time: f64,
    /// Steps completed.
    pub step: u64,
    /// Step size of the coming step, s.
    pub dt: f64,
    /// Total kinetic energy, J/m.
    pub kinetic_energy: f64,
    /// Total internal energy, J/m.
    pub internal_energy: f64,
    /// Total stored elastic energy, J/m.
    pub elastic_energy: f64,
    /// Per body, in [`Bodies`] order.
    pub bodies: Vec<BodySample>,
    /// Per boundary, in [`Boundaries`] order.
    pub boundaries: Vec<BoundarySample>,
    /// Per tracked point, in [`Tracked`] order.
    pub tracked: Vec<TrackedSample>,
}

/// Column names and units of the time series, in [`Sample::row`] order.
pub fn columns(world: &World) -> Vec<(String, String)> {
    let mut c: Vec<(String, String)> = [
        ("time", "s"),
        ("step", "1"),
        ("dt", "s"),
        ("kinetic_energy", "J/m"),
        ("internal_energy", "J/m"),
        ("elastic_energy", "J/m"),
    ]
    .iter()
    .map(|(n, u)| (n.to_string(), u.to_string()))
    .collect();
    let mut group = |prefix: &str, cols: &[(&str, &str)]| {
        for (s, u) in cols {
            c.push((format!("{prefix}_{s}"), u.to_string()));
        }
    };
    for b in &world.resource::<Bodies>().0 {
        group(&b.name, &BODY_COLUMNS);
    }
    for b in &world.resource::<Boundaries>().0 {
        group(&b.name, &BOUNDARY_COLUMNS);
    }
    for (name, _) in &world.resource::<Tracked>().0 {
        group(name, &TRACKED_COLUMNS);
    }
    c
}

impl Sample {
    /// The sample of the world's current state `st` (read in id order).
    pub fn of(world: &World, st: &State) -> Self {
        let clock = world.resource::<SimClock>();
        let nb = world.resource::<Bodies>().0.len();
        let mut bodies = vec![BodySample::default(); nb];
        // 1/(4G) and 1/(2K) per material, for the stored elastic energy.
        let moduli: Vec<(f64, f64)> = world
            .resource::<MaterialTable>()
            .entries
            .iter()
            .map(|(_, m)| (0.25 / m.shear_modulus(), 0.5 / m.bulk_modulus()))
            .collect();
        for i in 0..st.id.len() {
            let b = &mut bodies[st.body[i] as usize];
            b.kinetic_energy += 0.5 * st.mass[i] * st.v[i].length_squared();
            b.internal_energy += st.mass[i] * st.e[i];
            if st.valid[i] {
                let (g4, k2) = moduli[st.material[i] as usize];
                let t = &st.tau[i];
                let tt = t[0] * t[0] + t[1] * t[1] + t[2] * t[2] + 2.0 * t[3] * t[3];
                b.elastic_energy += st.mass[i] / st.rho[i] * (tt * g4 + st.p[i] * st.p[i] * k2);
            }
            b.max_eq_strain = b.max_eq_strain.max(st.eps_p[i]);
            if !st.valid[i] {
                b.invalid += 1.0;
            }
        }
        let boundaries = world
            .resource::<Boundaries>()
            .0
            .iter()
            .map(|b| BoundarySample {
                fx: b.force.x,
                fy: b.force.y,
                displacement: b.displacement.length(),
            })
            .collect();
        let tracked = world
            .resource::<Tracked>()
            .0
            .iter()
            .map(|&(_, i)| TrackedSample {
                x: st.x[i].x,
                y: st.x[i].y,
                vx: st.v[i].x,
                vy: st.v[i].y,
                sxx: st.get(Quantity::Sxx, i),
                syy: st.get(Quantity::Syy, i),
                eq_strain: st.eps_p[i],
            })
            .collect();
        Self {
            time: clock.t,
            step: clock.step,
            dt: clock.dt,
            kinetic_energy: bodies.iter().map(|b| b.kinetic_energy).sum(),
            internal_energy: bodies.iter().map(|b| b.internal_energy).sum(),
            elastic_energy: bodies.iter().map(|b| b.elastic_energy).sum(),
            bodies,
            boundaries,
            tracked,
        }
    }

    /// The values in [`columns`] order.
    pub fn row(&self) -> Vec<f64> {
        let mut row = vec![
            self.time,
            self.step as f64,
            self.dt,
            self.kinetic_energy,
            self.internal_energy,
            self.elastic_energy,
        ];
        for b in &self.bodies {
            row.extend(b.values());
        }
        for b in &self.boundaries {
            row.extend([b.fx, b.fy, b.displacement]);
        }
        for t in &self.tracked {
            row.extend(t.values());
        }
        row
    }
}
