//! Components carried by particle and boundary entities.
//!
//! Every deformable particle (specimen, can, plate, block) carries the same set of components,
//! so all of them live in one archetype table and systems read them as column slices
//! (`Query::contiguous_iter_mut`), using the table row as the particle index. State that
//! changes during a run (validity, clamping) is a field, never a marker component, so a
//! particle never moves between tables.
//!
//! Boundary particles (fixed die walls, the moving punch) are entities of their own
//! archetype: they carry [`BoundaryParticle`] only and never enter SPH sums.
//!
//! Every component is `Serialize`/`Deserialize`: a checkpoint ([`crate::run::checkpoint`])
//! holds each of them for every particle, bit for bit.

use bevy_ecs::prelude::*;
use glam::DVec2;

/// Identity of a particle: the body it belongs to, its mass and whether it is held fixed.
#[derive(Component, Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
#[component(summary_tick)]
pub struct Particle {
    /// Index of the body in [`crate::resources::Bodies`].
    pub body: u16,
    /// Mass per unit thickness, kg/m (2D plane strain).
    pub mass: f64,
    /// Held fixed (a clamp): velocity stays zero, the particle still takes part in SPH sums.
    pub fixed: bool,
    /// Stable particle id (spawn order), written to every output table.
    pub id: u32,
}

/// Per-particle copy of the material constants used in inner loops.
#[derive(Component, Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
#[component(summary_tick)]
pub struct Material {
    /// Index into [`crate::resources::MaterialTable`].
    pub id: u16,
    /// Reference density ρ₀, kg/m³.
    pub rho0: f64,
    /// Bulk sound speed c₀ = √(K/ρ₀), m/s, used by the EOS (4) and artificial viscosity.
    pub c0: f64,
    /// Longitudinal wave speed c_L = √((K + 4G/3)/ρ₀), m/s, used by the time step.
    pub cl: f64,
    /// Shear modulus G, Pa.
    pub shear: f64,
}

/// Position and velocity.
#[derive(Component, Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
#[component(summary_tick)]
pub struct Kinematics {
    /// Position, m.
    pub x: DVec2,
    /// Velocity, m/s.
    pub v: DVec2,
}

/// Acceleration accumulated by the force systems of one step (momentum, contact, repulsion).
#[derive(Component, Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct Acceleration {
    /// Acceleration, m/s².
    pub a: DVec2,
}

/// Density, its rate and the pressure from the equation of state.
#[derive(Component, Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
#[component(summary_tick)]
pub struct Density {
    /// Density ρ, kg/m³.
    pub rho: f64,
    /// Rate dρ/dt from the continuity equation (5), kg/(m³·s).
    pub drho: f64,
    /// Pressure P = c₀²(ρ − ρ₀), Pa (4).
    pub p: f64,
}

/// Velocity gradient split into strain rate (7) and spin (8).
#[derive(Component, Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct StrainRate {
    /// Strain rate ε̇_xx, ε̇_yy, ε̇_xy, 1/s (plane strain: ε̇_zz = 0).
    pub d: [f64; 3],
    /// Spin Ω_xy = ½(∂vx/∂y − ∂vy/∂x), 1/s.
    pub w: f64,
}

/// Deviatoric stress (with τ_zz tracked for plane strain), its rate and plastic state.
#[derive(Component, Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
#[component(summary_tick)]
pub struct Stress {
    /// Deviatoric stress τ_xx, τ_yy, τ_zz, τ_xy, Pa.
    pub tau: [f64; 4],
    /// Jaumann rate dτ/dt (6) for the same four components, Pa/s.
    pub dtau: [f64; 4],
    /// von Mises equivalent stress σ_eq (14), Pa.
    pub seq: f64,
    /// Equivalent plastic strain ε_p.
    pub eps_p: f64,
    /// Plastic strain increment Δε_p of the last return mapping.
    pub dep: f64,
    /// Equivalent strain rate (10) seen by the Johnson-Cook terms, already divided by the
    /// quasi-static time scale S, 1/s.
    pub eps_rate: f64,
    /// Gray–Monaghan–Swift artificial stress R_xx, R_yy, R_xy divided by ρ², (m/s)².
    pub art: [f64; 3],
    /// The ε_p at which [`Self::hardening_pow`] was last computed (NaN: never).
    pub hardening_at: f64,
    /// max(ε_p, 0)ⁿ of the Johnson-Cook hardening at ε_p = [`Self::hardening_at`], kept so
    /// that a particle whose ε_p did not change since its last plastic check does not pay
    /// for the power again (the same value).
    pub hardening_pow: f64,
}

impl Default for Stress {
    fn default() -> Self {
        Self {
            tau: [0.0; 4],
            dtau: [0.0; 4],
            seq: 0.0,
            eps_p: 0.0,
            dep: 0.0,
            eps_rate: 0.0,
            art: [0.0; 3],
            hardening_at: f64::NAN,
            hardening_pow: 0.0,
        }
    }
}

/// Damage state and validity.
#[derive(Component, Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
pub struct Damage {
    /// Accumulated damage D (12).
    pub d: f64,
    /// A particle whose damage reached D_c is invalid: it leaves every SPH sum.
    pub valid: bool,
    /// Contact distance r₀ of the debris repulsion for an invalid particle, m: the spacing dx,
    /// or the distance to its nearest particle at the moment it failed if that was less (so
    /// the repulsion is born unloaded; see [`crate::systems::repulsion`]). 0 while valid.
    pub debris_r0: f64,
    /// The damage law's time-windowed stress state (`numerics.damage_time_window`): the
    /// exponential sums of (P, τ_xx, τ_yy, τ_zz, τ_xy) and of the weights, so that
    /// `window[k] / window[5]` is the windowed value from the first step on. Zero without a
    /// window.
    #[serde(default)]
    pub window: [f64; 6],
}

impl Default for Damage {
    fn default() -> Self {
        Self {
            window: [0.0; 6],
            debris_r0: 0.0,
            d: 0.0,
            valid: true,
        }
    }
}

/// Specific internal energy and its rate (18).
#[derive(Component, Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct Energy {
    /// Specific internal energy e, J/kg.
    pub e: f64,
    /// The part of de/dt booked at the kick (the heat of the artificial viscosity; the
    /// pressure and deviatoric work of a drift are booked into `e` by the constitutive
    /// pass), W/kg.
    pub de: f64,
    /// The power of the artificial stress on the particle, W/kg: work a numerical force does
    /// on the flow, booked by the energy audit beside the boundaries' work, not in `e`.
    #[serde(default)]
    pub de_art: f64,
}

/// A boundary particle of a wall or the punch (penalty contact only).
#[derive(Component, Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
pub struct BoundaryParticle {
    /// Position, m.
    pub x: DVec2,
    /// Initial position, m (a moving boundary is placed at `x0 + displacement`).
    pub x0: DVec2,
    /// Velocity, m/s.
    pub v: DVec2,
    /// Unit normal pointing toward the material.
    pub normal: DVec2,
    /// Index of the boundary in [`crate::resources::Boundaries`].
    pub boundary: u16,
    /// A sharp corner of the wall (its normal differs from both neighbours' by more than
    /// 20°): it pushes as a point, along the line of centres, not along its normal.
    pub corner: bool,
}

/// The bundle every deformable particle is spawned with.
#[derive(Bundle)]
pub struct ParticleBundle {
    /// Identity.
    pub particle: Particle,
    /// Material constants.
    pub material: Material,
    /// Position and velocity.
    pub kinematics: Kinematics,
    /// Acceleration.
    pub acceleration: Acceleration,
    /// Density and pressure.
    pub density: Density,
    /// Strain rate and spin.
    pub strain_rate: StrainRate,
    /// Stress and plastic state.
    pub stress: Stress,
    /// Damage and validity.
    pub damage: Damage,
    /// Internal energy.
    pub energy: Energy,
}

impl Material {
    /// The per-particle constants of material `id` with specification `spec`.
    pub fn from_spec(id: u16, spec: &crate::materials::MaterialSpec) -> Self {
        Self {
            id,
            rho0: spec.density,
            c0: spec.bulk_sound_speed(),
            cl: spec.longitudinal_sound_speed(),
            shear: spec.shear_modulus(),
        }
    }

    /// The EOS (4): P = c₀²(ρ − ρ₀), Pa.
    #[inline(always)]
    pub fn pressure(&self, rho: f64) -> f64 {
        self.c0 * self.c0 * (rho - self.rho0)
    }
}

impl ParticleBundle {
    /// A particle at rest state (ρ = ρ₀, no stress, no damage) at `x` with velocity `v`.
    pub fn new(particle: Particle, material: Material, x: DVec2, v: DVec2) -> Self {
        Self {
            particle,
            material,
            kinematics: Kinematics { x, v },
            acceleration: Acceleration::default(),
            density: Density {
                rho: material.rho0,
                drho: 0.0,
                p: 0.0,
            },
            strain_rate: StrainRate::default(),
            stress: Stress::default(),
            damage: Damage::default(),
            energy: Energy::default(),
        }
    }
}
