//! The particle state read back from the world as columns in particle-id order
//! ([`crate::run::Simulation::state`]): what frames, series samples, measurements and the
//! summary are computed from.

use crate::scene::Quantity;
use glam::DVec2;

/// Per-particle state read back from the world (in id order from [`Simulation::state`]).
#[derive(Clone, Debug, Default)]
pub struct State {
    /// Particle id.
    pub id: Vec<u32>,
    /// Body index.
    pub body: Vec<u16>,
    /// Material index.
    pub material: Vec<u16>,
    /// Position.
    pub x: Vec<DVec2>,
    /// Velocity.
    pub v: Vec<DVec2>,
    /// Density.
    pub rho: Vec<f64>,
    /// Pressure.
    pub p: Vec<f64>,
    /// Deviatoric stress.
    pub tau: Vec<[f64; 4]>,
    /// von Mises stress.
    pub seq: Vec<f64>,
    /// Equivalent plastic strain.
    pub eps_p: Vec<f64>,
    /// Damage.
    pub damage: Vec<f64>,
    /// Validity.
    pub valid: Vec<bool>,
    /// Debris contact distance r₀ (0 while valid; [`crate::components::Damage::debris_r0`]).
    pub debris_r0: Vec<f64>,
    /// Mass.
    pub mass: Vec<f64>,
    /// Specific internal energy.
    pub e: Vec<f64>,
}

impl State {
    /// Value of a quantity for particle `i`.
    pub fn get(&self, q: Quantity, i: usize) -> f64 {
        match q {
            Quantity::X => self.x[i].x,
            Quantity::Y => self.x[i].y,
            Quantity::Vx => self.v[i].x,
            Quantity::Vy => self.v[i].y,
            Quantity::Sxx => -self.p[i] + self.tau[i][0],
            Quantity::Syy => -self.p[i] + self.tau[i][1],
            Quantity::Sxy => self.tau[i][3],
            Quantity::Pressure => self.p[i],
            Quantity::Seq => self.seq[i],
            Quantity::EqStrain => self.eps_p[i],
            Quantity::Damage => self.damage[i],
        }
    }
}
