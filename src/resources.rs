//! World resources: configuration, clock, material table, bodies, neighbour lists, errors.

use crate::kernel::CubicSpline;
use crate::materials::MaterialSpec;
use bevy_ecs::prelude::*;
use glam::DVec2;

/// Numerical configuration derived from the scene.
#[derive(Resource, Clone, Debug)]
pub struct SimConfig {
    /// Initial spacing, m.
    pub dx: f64,
    /// Kernel.
    pub kernel: CubicSpline,
    /// Courant number.
    pub cfl: f64,
    /// Artificial viscosity α, β.
    pub alpha: f64,
    /// β.
    pub beta: f64,
    /// Artificial stress ε and n; f = (W(r)/W(dx))ⁿ.
    pub art_eps: f64,
    /// n.
    pub art_n: f64,
    /// W(dx).
    pub w_dx: f64,
    /// Neighbour-list skin, m.
    pub skin: f64,
    /// Wall penalty strength as a multiple of c_L².
    pub wall_penalty: f64,
    /// Wall penalty range r₀, m.
    pub wall_range: f64,
    /// Coulomb friction coefficient µ of walls and punch (`numerics.wall_friction`; 0:
    /// frictionless).
    pub wall_friction: f64,
    /// Coulomb friction coefficient µ between bodies (`numerics.body_friction`; 0:
    /// frictionless).
    pub body_friction: f64,
    /// Quasi-static time scale S = v_sim / v_phys (1 when the run is not sped up).
    pub time_scale: f64,
    /// Damping of debris contacts as a fraction of critical (`numerics.debris_damping`).
    pub debris_damping: f64,
    /// δ-SPH density diffusion coefficient δ (0: off).
    pub density_diffusion: f64,
    /// Smoothing length of the damage laws' averaged stress state, m (0: each particle's
    /// own; `numerics.damage_smoothing` × h).
    pub damage_smoothing: f64,
    /// Time constant of the damage laws' low-pass of the stress state, s (0: none;
    /// `numerics.damage_time_window`).
    pub damage_time_window: f64,
    /// Particles whose D reaches D_c become invalid (`numerics.damage_coupling` = `Coupled` or
    /// `Erosion`); false: damage is an indicator only.
    pub damage_coupled: bool,
    /// D softens the yield stress (`numerics.damage_coupling = Coupled`).
    pub damage_softens: bool,
    /// Kernel-gradient correction of the velocity gradient (strain rate and spin) and of the
    /// stress term of the momentum equation.
    pub gradient_correction: bool,
    /// Stop when dt < this × first dt.
    pub dt_collapse_fraction: f64,
    /// Steps between sorts of the particle table into cell order (0: never; see
    /// [`crate::systems::reorder`]).
    pub reorder_every: u64,
    /// Particles can fail (a coupled damage law: the repulsion is in the schedule); the list
    /// build then keeps the repulsion's short lists.
    pub debris: bool,
    /// Pair sums in SSE2 lanes where the platform has them (`numerics.simd`).
    pub simd: bool,
    /// The lanes four pairs at a time (`numerics.avx2`, with `simd`), where this processor
    /// has AVX2: the same bits as two at a time.
    pub avx2: bool,
    /// The four-lane loops compiled for AVX-512VL (`numerics.avx512`, with `avx2`), where this
    /// processor has AVX-512F and AVX-512VL: the same bits.
    pub avx512: bool,
}

impl SimConfig {
    /// Radius of the neighbour lists: the kernel's support plus the skin.
    pub fn list_radius(&self) -> f64 {
        self.kernel.support() + self.skin
    }
}

/// Simulated time.
#[derive(Resource, Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct SimClock {
    /// Time at the start of the current step, s.
    pub t: f64,
    /// Step size of the current step, s.
    pub dt: f64,
    /// Step size of the previous step (the interval of the last drift), s; the density and
    /// stress updates at the start of a step use it.
    pub dt_prev: f64,
    /// Steps completed.
    pub step: u64,
    /// dt of the first step, s.
    pub dt_first: f64,
}

/// Material models by index (the `Material::id` of each particle).
#[derive(Resource, Clone, Debug, Default)]
pub struct MaterialTable {
    /// (name, spec).
    pub entries: Vec<(String, MaterialSpec)>,
}

/// One deformable body.
#[derive(Clone, Debug)]
pub struct BodyInfo {
    /// Name.
    pub name: String,
    /// Material index.
    pub material: u16,
    /// Particle count.
    pub particles: usize,
}

/// Deformable bodies by index (`Particle::body`).
#[derive(Resource, Clone, Debug, Default)]
pub struct Bodies(pub Vec<BodyInfo>);

/// One boundary (wall or punch).
#[derive(Clone, Debug)]
pub struct BoundaryInfo {
    /// Name.
    pub name: String,
    /// Velocity of a moving boundary, m/s (zero for a fixed wall).
    pub velocity: DVec2,
    /// Displacement so far, m.
    pub displacement: DVec2,
    /// Force exerted by the material on this boundary in the last step, N/m.
    pub force: DVec2,
    /// Prescribed motion (`None` for a fixed wall).
    pub motion: Option<Motion>,
}

/// The prescribed motion of a moving boundary.
#[derive(Clone, Debug)]
pub struct Motion {
    /// Unit direction of travel.
    pub dir: DVec2,
    /// The punch's speed program.
    pub program: crate::scene::PunchSpec,
}

/// Boundaries by index (`BoundaryParticle::boundary`).
#[derive(Resource, Clone, Debug, Default)]
pub struct Boundaries(pub Vec<BoundaryInfo>);

impl Boundaries {
    /// The boundaries' names, in index order.
    pub fn names(&self) -> Vec<String> {
        self.0.iter().map(|b| b.name.clone()).collect()
    }
}

/// The heat the contacts' Coulomb friction made in the step just computed, W/m: the work of
/// the friction forces against the sliding, −Σ F_f·v_rel ≥ 0. It is not added to any
/// particle's internal energy; the energy audit integrates it
/// ([`crate::run::energy`]).
#[derive(Resource, Clone, Copy, Debug, Default)]
pub struct FrictionHeat {
    /// Wall and punch contacts (`numerics.wall_friction`).
    pub walls: f64,
    /// Contacts between bodies (`numerics.body_friction`).
    pub bodies: f64,
}

/// The work the contacts' normal forces take from the material (the penalty springs of
/// walls, punch and bodies store it, the repulsion of failed particles and its dashpots store
/// and dissipate it). With [`FrictionHeat`] it is LS-DYNA's sliding-interface energy; the
/// energy audit integrates it ([`crate::run::energy`]).
///
/// The contact systems add each row's normal contact acceleration to `accel` and the power
/// of the wall and punch forces on the boundaries' motion to `boundary_power`; the kick
/// ([`crate::systems::integrate`]) then books the step's power with the kick's mean velocity
/// v̄ = (v^{n−½} + v^{n+½})/2, −Σ mᵢ a_c,ᵢ·v̄ᵢ + `boundary_power`, which is exactly the
/// contacts' share of the kick's change of kinetic energy, and clears the two.
#[derive(Resource, Clone, Debug, Default)]
pub struct ContactWork {
    /// Per row, the normal contact acceleration of this step, m/s².
    pub accel: Vec<DVec2>,
    /// Σ mᵢ a_n·v_b over the wall and punch contacts of this step, W/m.
    pub boundary_power: f64,
    /// The power the contacts took from the material in the step just taken, W/m.
    pub power: f64,
}

impl ContactWork {
    /// `accel` sized for `n` rows (zero when it was not).
    pub fn rows(&mut self, n: usize) -> &mut [DVec2] {
        if self.accel.len() != n {
            self.accel.clear();
            self.accel.resize(n, DVec2::ZERO);
        }
        &mut self.accel
    }

    /// `work`'s rows, or `spare`'s where the world has no [`ContactWork`] (a system run on
    /// its own, as the tests do).
    pub fn rows_of<'a>(
        work: Option<&'a mut ContactWork>,
        spare: &'a mut Vec<DVec2>,
        n: usize,
    ) -> &'a mut [DVec2] {
        match work {
            Some(w) => w.rows(n),
            None => {
                spare.resize(n, DVec2::ZERO);
                spare
            }
        }
    }
}

/// The power of the artificial stress on the material in the step just computed, W/m:
/// Σᵢ mᵢ `Energy::de_art`. A numerical force, like the hourglass control of a finite-element
/// code, it does work on the flow; the energy audit integrates it beside the boundaries'
/// work ([`crate::run::energy`]).
#[derive(Resource, Clone, Copy, Debug, Default)]
pub struct ArtificialStressWork {
    /// W/m.
    pub power: f64,
}

/// A listed pair inside the kernel support, with its kernel values.
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
#[repr(C)]
pub struct ActivePair {
    /// Wᵢⱼ.
    pub w: f64,
    /// (dW/dr)/r, so that ∇ᵢWᵢⱼ = xᵢⱼ f.
    pub f: f64,
    /// The neighbour (table row).
    pub j: u32,
}

impl ActivePair {
    /// [W, (dW/dr)/r], for the four-lane loops' 16-byte loads.
    #[inline(always)]
    pub fn wf(&self) -> &[f64; 2] {
        // SAFETY: `repr(C)` with `w` and `f` first, consecutive (asserted below).
        unsafe { &*(self as *const Self).cast::<[f64; 2]>() }
    }

    /// [W, (dW/dr)/r], for the four-lane loops' 16-byte stores.
    #[inline(always)]
    pub fn wf_mut(&mut self) -> &mut [f64; 2] {
        // SAFETY: as [`Self::wf`].
        unsafe { &mut *(self as *mut Self).cast::<[f64; 2]>() }
    }
}

const _: () = {
    assert!(std::mem::offset_of!(ActivePair, w) == 0);
    assert!(std::mem::offset_of!(ActivePair, f) == 8);
};

/// Verlet neighbour lists with a skin.
///
/// Same-body SPH pairs are stored once (a half list in compressed rows): row `i` of the
/// particle table lists its same-body neighbours `j > i` in
/// `pairs[start[i] .. start[i + 1]]`, both valid and within the list radius; `reach[i]` is
/// the largest row `i` or any of its listed `j` (the span a symmetric pair pass writes, see
/// [`crate::systems::neighbors::pair_pass`]). The density pass evaluates the kernel of every
/// listed pair and keeps the pairs inside the support, with (W, (dW/dr)/r), in `active` for
/// the momentum pass of the same step (`active_fresh`; the neighbour system clears it every
/// step). `cidx`/`ccount` list valid particles of *other* bodies
/// (contact candidates) with `cstride`; `bidx`/`bcount` list nearby boundary particles
/// (indices into [`BoundarySnapshot`]) with `bstride`, for every particle, valid or not.
#[derive(Resource, Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct NeighborList {
    /// Start of each particle's row in `pairs` (len n + 1).
    pub start: Vec<u32>,
    /// Same-body neighbours `j > i` (table rows), both valid at the build. A particle that
    /// failed since the build stays listed until the next one: a pass over these pairs
    /// skips the invalid ones itself (the shipped passes do it through the NaN position of
    /// [`crate::systems::neighbors::PairRec`]).
    pub pairs: Vec<u32>,
    /// max(i, listed j) per particle.
    pub reach: Vec<u32>,
    /// The listed pairs inside the kernel support at the current positions, with their
    /// kernel values: row `i` holds `active_count[i]` entries from `start[i]` on (the rest of
    /// the row's slots are stale).
    pub active: Vec<ActivePair>,
    /// Entries of each row of `active`.
    pub active_count: Vec<u32>,
    /// `active` holds this step's pairs.
    pub active_fresh: bool,
    /// Kernel-gradient correction M⁻ᵀ per particle (row-major 2×2) of this step, written by
    /// the strain-rate system with `numerics.gradient_correction` and used by the momentum
    /// equation (identity where M is singular; empty without the correction).
    pub lcorr: Vec<[f64; 4]>,
    /// Positions at the last rebuild.
    pub x_build: Vec<DVec2>,
    /// Cross-body slots per particle.
    pub cstride: usize,
    /// The particles with a contact candidate within body contact's range plus the skin at
    /// the build ([`crate::systems::body_contact::range`]), ascending: the only rows that
    /// can come within the range before the next build.
    pub contact_rows: Vec<u32>,
    /// Cross-body (contact) neighbour count per particle: valid particles of other bodies
    /// within the list radius.
    pub ccount: Vec<u32>,
    /// Cross-body neighbour indices (table rows), valid at the build (see `pairs`).
    pub cidx: Vec<u32>,
    /// Boundary slots per particle.
    pub bstride: usize,
    /// Boundary neighbour count per particle.
    pub bcount: Vec<u32>,
    /// Boundary neighbour indices.
    pub bidx: Vec<u32>,
    /// The particle had a boundary particle within the wall laws' reach plus the skin at
    /// the build ([`crate::systems::wall_contact::reach`]): the only rows the wall contact and
    /// the wall guard can act on before the next build.
    pub near_wall: Vec<bool>,
    /// The list build's per-chunk buffers, kept across builds (scratch: a checkpoint
    /// leaves them out).
    #[serde(skip)]
    pub build_chunks: Vec<crate::systems::neighbors::ChunkLists>,
    /// Boundary positions at the last rebuild.
    pub bx_build: Vec<DVec2>,
    /// Start of each particle's row in `didx` (len n + 1).
    pub dstart: Vec<u32>,
    /// Repulsion candidates, any body, valid or not: every other particle within the
    /// repulsion's range plus the skin (empty where no particle can fail).
    pub didx: Vec<u32>,
    /// Rows the repulsion visits: the invalid particles and those with an invalid
    /// candidate (set by the build, extended by [`NeighborList::mark_failed`]).
    pub near_debris: Vec<bool>,
    /// Rebuilds so far.
    pub rebuilds: u64,
    /// Sorts of the particle table into cell order so far ([`crate::systems::reorder`]).
    pub reorders: u64,
    /// Force a rebuild at the next step (set when the particle table is reordered or
    /// reloaded). A failure does not need one: the passes leave invalid particles out of
    /// the listed pairs ([`crate::systems::neighbors::PairRec`]).
    pub dirty: bool,
}

impl NeighborList {
    /// The kernel-gradient correction of this step for a table of `n` rows, where the scene
    /// asks for it (`numerics.gradient_correction`) and the strain-rate system left it.
    pub fn correction(&self, cfg: &SimConfig, n: usize) -> Option<&[[f64; 4]]> {
        (cfg.gradient_correction && self.lcorr.len() == n).then_some(&self.lcorr[..])
    }

    /// Contact candidates of particle `i` (valid particles of other bodies).
    #[inline(always)]
    pub fn cross(&self, i: usize) -> &[u32] {
        let s = i * self.cstride;
        &self.cidx[s..s + self.ccount[i] as usize]
    }

    /// Boundary particles near particle `i` (indices into [`BoundarySnapshot`]).
    #[inline(always)]
    pub fn boundary(&self, i: usize) -> &[u32] {
        let s = i * self.bstride;
        &self.bidx[s..s + self.bcount[i] as usize]
    }

    /// Repulsion candidates of particle `i`.
    #[inline(always)]
    pub fn debris(&self, i: usize) -> &[u32] {
        &self.didx[self.dstart[i] as usize..self.dstart[i + 1] as usize]
    }

    /// Marks particle `i`, just failed, and its repulsion candidates as rows the repulsion
    /// visits.
    pub fn mark_failed(&mut self, i: usize) {
        if self.dstart.len() != self.near_debris.len() + 1 || i >= self.near_debris.len() {
            return;
        }
        self.near_debris[i] = true;
        for k in self.dstart[i] as usize..self.dstart[i + 1] as usize {
            let j = self.didx[k] as usize;
            self.near_debris[j] = true;
        }
    }
}

/// Boundary particle state mirrored as flat arrays for contact loops (rows of the boundary
/// table).
#[derive(Resource, Clone, Debug, Default)]
pub struct BoundarySnapshot {
    /// Positions.
    pub x: Vec<DVec2>,
    /// Velocities.
    pub v: Vec<DVec2>,
    /// Normals.
    pub n: Vec<DVec2>,
    /// Boundary index.
    pub boundary: Vec<u16>,
    /// Sharp-corner flags.
    pub corner: Vec<bool>,
    /// The entity of each slot, in query order: a slot's position and velocity are copied
    /// again only when its component changed, so the order is checked each step.
    pub entity: Vec<bevy_ecs::entity::Entity>,
}

/// A numerical blow-up: where and what.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct BlowUp {
    /// Step.
    pub step: u64,
    /// Time, s.
    pub time: f64,
    /// Particle id (or `None` for a global quantity).
    pub particle: Option<u32>,
    /// Body name.
    pub body: String,
    /// Quantity that went wrong.
    pub quantity: String,
    /// Its value.
    pub value: f64,
    /// Explanation.
    pub message: String,
}

impl std::fmt::Display for BlowUp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "step {} t = {:.6e} s: {}",
            self.step, self.time, self.message
        )?;
        if let Some(p) = self.particle {
            write!(f, " (particle {p}, body `{}`", self.body)?;
        } else {
            write!(f, " (body `{}`", self.body)?;
        }
        write!(f, ", {} = {:e})", self.quantity, self.value)
    }
}

/// Set by a system that finds the state unusable; the driver stops the run.
#[derive(Resource, Clone, Debug, Default)]
pub struct SimError(pub Option<BlowUp>);

/// Axis-aligned box a valid particle must stay inside (the die, or a margin around the
/// initial layout).
#[derive(Resource, Clone, Copy, Debug)]
pub struct Domain {
    /// Lower corner.
    pub min: DVec2,
    /// Upper corner.
    pub max: DVec2,
}
