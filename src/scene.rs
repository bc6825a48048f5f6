//! Scene files (RON): materials, bodies, boundaries, numerics, run length, outputs.
//!
//! A scene is read with `deny_unknown_fields` everywhere, then validated; every error names
//! the file, the line, the field, the value and what is allowed. `--set path=value`
//! overrides act on the parsed scene (dotted path; list items by index or by `name`).

use crate::error::{Invalid, ensure, range};
use crate::materials::{self, MaterialSpec};
use glam::DVec2;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// An error a user can meet while reading a scene.
#[derive(thiserror::Error, Debug)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{file}: cannot read scene: {message}")]
    Io {
        /// File.
        file: String,
        /// What went wrong.
        message: String,
    },
    /// RON syntax or schema error (unknown field, wrong type).
    #[error("{file}:{line}:{col}: {message}")]
    Parse {
        /// File.
        file: String,
        /// Line (1-based).
        line: usize,
        /// Column (1-based).
        col: usize,
        /// Message.
        message: String,
    },
    /// A value a check refuses ([`crate::error::Invalid`] with its file and line).
    #[error("{file}:{line}: {field} = {value}: {allowed}")]
    Invalid {
        /// File.
        file: String,
        /// Line of the field (best effort; 0 when given on the command line).
        line: usize,
        /// Dotted field path.
        field: String,
        /// Value found.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// A `--set` override that does not apply.
    #[error("--set {key}={value}: {message}")]
    Override {
        /// Dotted key.
        key: String,
        /// Value given.
        value: String,
        /// What is wrong.
        message: String,
    },
}

/// A whole scene.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Short name; outputs go to `out/<name>` by default.
    pub name: String,
    /// Free text shown by `ecap-ecs scenes`.
    #[serde(default)]
    pub description: String,
    /// Materials by name: a library entry or a full specification.
    pub materials: BTreeMap<String, MaterialEntry>,
    /// Deformable bodies.
    pub bodies: Vec<BodySpec>,
    /// Boundaries (walls, punch) made of boundary particles along line segments.
    #[serde(default)]
    pub boundaries: Vec<BoundarySpec>,
    /// The ECAP die, built from parameters as fixed wall particles (boundary `die`).
    #[serde(default)]
    pub die: Option<crate::die::DieSpec>,
    /// The punch: a moving boundary across the entry channel (boundary `punch`).
    #[serde(default)]
    pub punch: Option<PunchSpec>,
    /// Probes P1..Pn along the exit channel, sampled from the final state.
    #[serde(default)]
    pub probes: Option<ProbeSpec>,
    /// Numerical parameters.
    pub numerics: Numerics,
    /// Run length.
    pub run: RunSpec,
    /// Outputs.
    #[serde(default)]
    pub output: OutputSpec,
    /// Points whose state is recorded in the time series at every sample.
    #[serde(default)]
    pub tracked: Vec<TrackedPoint>,
    /// Quantities measured from the run into `summary.json` → `measured`.
    #[serde(default)]
    pub measure: Vec<Measure>,
}

/// A material: from the shipped library by name, or given in full.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[allow(clippy::large_enum_variant)] // a scene holds a handful of entries
pub enum MaterialEntry {
    /// A shipped library material (`ecap-ecs materials` lists them).
    Library(String),
    /// A full specification.
    Custom(MaterialSpec),
}

/// A deformable body.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodySpec {
    /// Body name (unique).
    pub name: String,
    /// Material name (a key of `materials`).
    pub material: String,
    /// Shape filled with particles on a square lattice of spacing `numerics.dx`.
    pub shape: Shape,
    /// Initial velocity field.
    #[serde(default)]
    pub velocity: InitialVelocity,
    /// Regions whose particles are held fixed (clamps); they stay in SPH sums.
    #[serde(default)]
    pub fixed: Vec<Rect>,
}

/// An axis-aligned rectangle, metres.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Rect {
    /// Lower-left corner (x, y), m.
    pub min: (f64, f64),
    /// Upper-right corner (x, y), m.
    pub max: (f64, f64),
}

impl Rect {
    /// Whether the point lies inside (closed).
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.min.0 && x <= self.max.0 && y >= self.min.1 && y <= self.max.1
    }
}

/// Shapes a body can take.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Shape {
    /// A filled rectangle.
    Rectangle(Rect),
    /// A rectangle with a rectangular hole (a can).
    RectangleWithHole {
        /// Outer rectangle.
        outer: Rect,
        /// Hole (must lie inside `outer`).
        hole: Rect,
    },
    /// An annulus (ring).
    Annulus {
        /// Centre (x, y), m.
        centre: (f64, f64),
        /// Inner radius, m (0 for a disc).
        inner_radius: f64,
        /// Outer radius, m.
        outer_radius: f64,
    },
}

impl Shape {
    /// The bounding box (min, max), m.
    pub fn bounds(&self) -> ((f64, f64), (f64, f64)) {
        match self {
            Shape::Rectangle(r) => (r.min, r.max),
            Shape::RectangleWithHole { outer, .. } => (outer.min, outer.max),
            Shape::Annulus {
                centre,
                outer_radius,
                ..
            } => (
                (centre.0 - outer_radius, centre.1 - outer_radius),
                (centre.0 + outer_radius, centre.1 + outer_radius),
            ),
        }
    }

    /// Whether `p` lies strictly inside the shape's material (a point on its edge, or on the
    /// edge of a can's hole, does not).
    pub fn covers(&self, p: DVec2) -> bool {
        let inside = |r: &Rect| p.x > r.min.0 && p.x < r.max.0 && p.y > r.min.1 && p.y < r.max.1;
        match self {
            Shape::Rectangle(r) => inside(r),
            Shape::RectangleWithHole { outer, hole } => inside(outer) && !hole.contains(p.x, p.y),
            Shape::Annulus {
                centre,
                inner_radius,
                outer_radius,
            } => {
                let r = p.distance(DVec2::new(centre.0, centre.1));
                r > *inner_radius && r < *outer_radius
            }
        }
    }
}

/// Lattice points (square, spacing dx, centres offset by dx/2) filling a shape.
pub fn lattice(shape: &Shape, dx: f64) -> Vec<DVec2> {
    let fill = |min: (f64, f64), max: (f64, f64), keep: &dyn Fn(DVec2) -> bool| {
        let nx = ((max.0 - min.0) / dx + 1e-6).floor() as usize;
        let ny = ((max.1 - min.1) / dx + 1e-6).floor() as usize;
        // Centre the lattice when the size is not a whole number of spacings.
        let ox = min.0 + 0.5 * ((max.0 - min.0) - nx as f64 * dx);
        let oy = min.1 + 0.5 * ((max.1 - min.1) - ny as f64 * dx);
        let mut pts = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                let p = DVec2::new(ox + (i as f64 + 0.5) * dx, oy + (j as f64 + 0.5) * dx);
                if keep(p) {
                    pts.push(p);
                }
            }
        }
        pts
    };
    match shape {
        Shape::Rectangle(r) => fill(r.min, r.max, &|_| true),
        Shape::RectangleWithHole { outer, hole } => fill(outer.min, outer.max, &|p| {
            !(p.x > hole.min.0 && p.x < hole.max.0 && p.y > hole.min.1 && p.y < hole.max.1)
        }),
        Shape::Annulus {
            centre,
            inner_radius,
            outer_radius,
        } => {
            let c = DVec2::new(centre.0, centre.1);
            fill(
                (centre.0 - outer_radius, centre.1 - outer_radius),
                (centre.0 + outer_radius, centre.1 + outer_radius),
                &|p| {
                    let r = (p - c).length();
                    r >= *inner_radius && r <= *outer_radius
                },
            )
        }
    }
}

/// Initial velocity of a body.
#[derive(Clone, Debug, Serialize, Deserialize, Default)]
pub enum InitialVelocity {
    /// At rest.
    #[default]
    Rest,
    /// Uniform velocity, m/s.
    Uniform {
        /// x component, m/s.
        vx: f64,
        /// y component, m/s.
        vy: f64,
    },
    /// First bending mode of a cantilever clamped at `x0` (Gray, Monaghan & Swift 2001):
    /// v_y = v_f c₀ [M(cos kx − cosh kx) − N(sin kx − sinh kx)]/Q with x measured from `x0`.
    CantileverMode1 {
        /// Amplitude factor V_f.
        v_f: f64,
        /// Free length L, m.
        length: f64,
        /// kL (1.87510 for mode 1).
        kl: f64,
        /// x of the clamp edge, m.
        x0: f64,
    },
}

/// A boundary: boundary particles along segments, fixed or moving.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundarySpec {
    /// Name (unique).
    pub name: String,
    /// Segments ((x0, y0), (x1, y1)), m. Walking from the first point to the second, the
    /// material is on the left; extra layers go to the right.
    pub segments: Vec<((f64, f64), (f64, f64))>,
    /// Layers of boundary particles, spaced dx.
    #[serde(default = "one_u32")]
    pub layers: u32,
}

fn one_u32() -> u32 {
    1
}

/// How the bodies of a scene meet (`numerics.body_interface`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum BodyInterface {
    /// Separate bodies: SPH sums stay inside a body and bodies touch through the penalty
    /// contact of [`crate::systems::body_contact`] (frictionless unless
    /// `numerics.body_friction` > 0), free to slide and to separate. The paper states this
    /// ("the contact between any two parts of the specimen, the can and die, is smooth
    /// without friction").
    #[default]
    Contact,
    /// One continuum: SPH sums run across bodies, each particle with its own material, as
    /// a particle set of two types; the interface can neither slide nor open (see
    /// [`crate::systems::bonded`] for the forms the pairs across it take). Not with
    /// `gradient_correction`.
    Bonded,
}

/// How a damage law acts on the material (`numerics.damage_coupling`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum DamageCoupling {
    /// The paper's model (§2.2): D softens the yield stress (9) and a particle whose D reaches
    /// D_c becomes invalid and is pushed away by the repulsion (19).
    #[default]
    Coupled,
    /// Damage as an indicator, as finite-element codes usually run a ductile-fracture
    /// criterion (e.g. DEFORM's): D of (12), (13) accumulates along the flow with the same η,
    /// rate and temperature, but does not soften the yield stress and no particle becomes
    /// invalid, so D may pass D_c; the flow is that of the scene without a damage law, and
    /// the schedule has no repulsion system.
    Uncoupled,
    /// Failure without softening: D accumulates as an indicator that leaves the yield stress
    /// whole, and a particle whose D reaches D_c becomes invalid and is pushed away by the
    /// repulsion, as in `Coupled`. This is how a fracture criterion (Cockcroft–Latham, a
    /// triaxiality cut-off) is calibrated and used: on a test whose flow curve it does not
    /// change, with the failed material removed (DEFORM's element deletion, LS-DYNA's
    /// `*MAT_ADD_EROSION`).
    Erosion,
}

impl DamageCoupling {
    /// Particles fail (become invalid) when D reaches D_c.
    pub fn invalidates(self) -> bool {
        matches!(self, Self::Coupled | Self::Erosion)
    }
    /// D softens the yield stress ((1 − D)·Y, the paper's (9)).
    pub fn softens(self) -> bool {
        self == Self::Coupled
    }
}

/// How walls and the punch act on the material (`numerics.wall_model`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum WallModel {
    /// Penalty springs from the boundary particles ([`crate::systems::wall_contact`]), the
    /// walls outside the SPH sums.
    #[default]
    Penalty,
    /// Ghost (mirror) particles: every particle near a wall gets an image reflected across
    /// it, which enters the density, strain-rate, momentum and energy sums of the particles
    /// near the wall (free slip; [`crate::systems::ghost`]). The penalty and the wall guard
    /// stay as a safety net (`ghost_wall_range_over_dx`). Not with `gradient_correction`.
    /// An image enters only the sums of its source's body (with a bonded interface too).
    Ghost,
}

/// The default of [`Numerics::ghost_wall_range_over_dx`].
pub const GHOST_WALL_RANGE_OVER_DX: f64 = 0.25;

/// Numerical parameters.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Numerics {
    /// Initial particle spacing, m.
    pub dx: f64,
    /// Smoothing length over spacing, h/dx (paper: 1.5).
    #[serde(default = "d_h_over_dx")]
    pub h_over_dx: f64,
    /// Courant number C in dt = C·h / max(c_L + |v|).
    #[serde(default = "d_cfl")]
    pub cfl: f64,
    /// Artificial viscosity α (Monaghan).
    #[serde(default = "d_one")]
    pub alpha: f64,
    /// Artificial viscosity β.
    #[serde(default = "d_one")]
    pub beta: f64,
    /// Artificial stress ε (Gray, Monaghan & Swift 2001; 0 switches it off).
    #[serde(default = "d_as_eps")]
    pub art_stress_eps: f64,
    /// Artificial stress exponent n.
    #[serde(default = "d_as_n")]
    pub art_stress_n: f64,
    /// Neighbour-list skin as a fraction of dx (lists are rebuilt when two particles, or a
    /// particle and a boundary particle, may have closed in by more than the skin since the
    /// last build).
    #[serde(default = "d_skin")]
    pub skin_over_dx: f64,
    /// Penalty strength of walls and punch, as a multiple of c_L² (0.25 keeps the penalty's
    /// own oscillation period well above the CFL step at range dx/2).
    #[serde(default = "d_penalty")]
    pub wall_penalty: f64,
    /// Range of the wall and punch penalty as a fraction of dx: a body's surface lies dx/2
    /// beyond its outer particle centres, so contact starts at dx/2 from the wall surface.
    #[serde(default = "d_half")]
    pub wall_range_over_dx: f64,
    /// How walls and the punch act: [`WallModel::Penalty`] (default) or
    /// [`WallModel::Ghost`].
    #[serde(default)]
    pub wall_model: WallModel,
    /// With `wall_model = Ghost`, the range of the penalty that stays as a safety net, as a
    /// fraction of dx (default [`GHOST_WALL_RANGE_OVER_DX`] = 0.25: it acts only on a
    /// particle that came within half its spacing of the wall). At dx/2 the penalty pushes
    /// a wall row that is compressed along the wall's normal (a block pre-compressed by
    /// 10⁻³ in a ghost box: wall row σ_yy 3.5 % below the interior's, against 0.0 % at dx/4,
    /// `tests/ghost_walls.rs`). The punch still starts `wall_range_over_dx`·dx above the
    /// specimen.
    #[serde(default)]
    pub ghost_wall_range_over_dx: Option<f64>,
    /// With `wall_model = Ghost`, the walls only push (default): an image pair whose
    /// normal stress across the wall is tensile leaves the sums, so the material can leave a
    /// wall. `false`: a bilateral (sticking) mirror wall.
    #[serde(default = "d_true")]
    pub ghost_unilateral: bool,
    /// With `wall_model = Ghost`, the length over which the image pairs fade in from a
    /// re-entrant die corner (the inner corner), as a multiple of dx (0, the default: none;
    /// a particle that rounds the corner then meets the images of the wall ahead at once).
    #[serde(default)]
    pub ghost_corner_taper_over_dx: f64,
    /// Coulomb friction coefficient µ between every body and the walls and punch (0, the
    /// default: frictionless, as in the paper). Each wall contact then also pushes against
    /// the particle's sliding velocity relative to the wall with µ times its normal force,
    /// capped so that it at most halts the sliding within the step (see
    /// [`crate::systems::wall_contact`]). Contacts between bodies stay frictionless unless
    /// `body_friction` is set.
    #[serde(default)]
    pub wall_friction: f64,
    /// Coulomb friction coefficient µ between particles of different deformable bodies (core
    /// and can, block and block; 0, the default: frictionless, as in the paper). Each body
    /// contact then also pushes against the pair's sliding velocity with µ times its normal
    /// force, capped so that it at most halves the sliding within the step (a regularised
    /// stick; see [`crate::systems::body_contact`]).
    #[serde(default)]
    pub body_friction: f64,
    /// Correct the velocity gradient with M⁻¹ (Randles & Libersky 1996) so that it is exact
    /// for linear fields near free surfaces too, and use the same corrected kernel gradient in
    /// the stress term of the momentum equation (Bonet & Lok 1999).
    #[serde(default)]
    pub gradient_correction: bool,
    /// Damping of the contacts of invalid (failed) particles — debris on material, debris on
    /// debris — as a fraction ζ of the critical damping of the contact spring (see
    /// [`crate::systems::repulsion`]): 1 makes a debris contact perfectly inelastic along
    /// its normal (fragments neither rebound nor stick), 0 is the paper's elastic repulsion.
    #[serde(default = "d_one")]
    pub debris_damping: f64,
    /// δ-SPH density diffusion δ (Molteni & Colagrossi 2009; 0 switches it off, 0.1 is usual).
    #[serde(default)]
    pub density_diffusion: f64,
    /// Stress state and plastic increment read by the damage laws, averaged over the
    /// kernel: the smoothing length of the averaging kernel as a fraction s of h (its
    /// support 2sh lies within the neighbour lists). 0 (default): each particle's own
    /// stress, as the paper and the particle codes LAMMPS MACHDYN and SPHinXsys read it;
    /// see [`crate::systems::damage_state`].
    #[serde(default)]
    pub damage_smoothing: f64,
    /// Time window τ_w of the stress state the damage laws read, s: a first-order low-pass
    /// (exponential average, start-up normalised) of P and τ with time constant τ_w, taken
    /// after the kernel average. Under the quasi-static speed-up the stress oscillates with
    /// elastic waves that the slow process does not have; a window longer than their transit
    /// and shorter than a material point's passage through the shear zone keeps the
    /// quasi-static stress (docs/physics.md §2.5). 0 (default): this step's stress.
    #[serde(default)]
    pub damage_time_window: f64,
    /// How bodies meet: [`BodyInterface::Contact`] (default) or [`BodyInterface::Bonded`].
    #[serde(default)]
    pub body_interface: BodyInterface,
    /// How a damage law acts: [`DamageCoupling::Coupled`] (the paper's model, default),
    /// [`DamageCoupling::Erosion`] (failure without softening, the ECAP scenes) or
    /// [`DamageCoupling::Uncoupled`] (damage as an indicator only).
    #[serde(default)]
    pub damage_coupling: DamageCoupling,
    /// Stop when dt falls below this fraction of the first step's dt.
    #[serde(default = "d_dt_floor")]
    pub dt_collapse_fraction: f64,
    /// Steps between sorts of the particle table into the Z order of the neighbour cells, so
    /// that neighbours are close in memory (0, the default: never; see
    /// [`crate::systems::reorder`]). Results agree to round-off with any period.
    #[serde(default)]
    pub reorder_every: u64,
    /// Evaluate the density and momentum pair sums two pairs at a time in SSE2 lanes
    /// (x86-64; default on). The kernel values are the scalar code's to the bit; each row's
    /// sum is added in two lanes, so results agree with `simd: false` to round-off (see
    /// [`crate::systems::neighbors`]). Off: the scalar loops.
    #[serde(default = "d_true")]
    pub simd: bool,
    /// With `simd`, take the pairs four at a time in AVX lanes where the processor has AVX2
    /// (found at run time; default on). Every lane uses the two-lane code's expressions and
    /// the four lanes' sums are added in the two-lane order, so the results are the same to
    /// the bit with or without AVX2 (`tests/simd.rs`): a run does not depend on the node it
    /// lands on.
    #[serde(default = "d_true")]
    pub avx2: bool,
    /// With `simd` and `avx2`, run the four-lane pair loops compiled for AVX-512VL (the EVEX
    /// encoding's 32 vector registers) where the processor has AVX-512F and AVX-512VL (found
    /// at run time; default on): the same arithmetic on the same lanes, so the same bits.
    #[serde(default = "d_true")]
    pub avx512: bool,
}

fn d_true() -> bool {
    true
}

fn d_h_over_dx() -> f64 {
    1.5
}
fn d_cfl() -> f64 {
    0.25
}
fn d_one() -> f64 {
    1.0
}
fn d_penalty() -> f64 {
    0.25
}
fn d_half() -> f64 {
    0.5
}
fn d_as_eps() -> f64 {
    0.3
}
fn d_as_n() -> f64 {
    4.0
}
fn d_skin() -> f64 {
    0.3
}
fn d_dt_floor() -> f64 {
    1e-3
}

/// Run length.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSpec {
    /// Simulated end time, s.
    pub end_time: f64,
    /// Step limit (safety net).
    #[serde(default)]
    pub max_steps: Option<u64>,
    /// With a punch: the largest kinetic/internal energy ratio allowed after the punch's ramp
    /// (default 0.1; `None` switches the check off). A sample above it stops the run with a
    /// diagnostic (quantity `ke_ie`, the body with the most kinetic energy): the inertia is no
    /// longer small against the plastic work and the quasi-static results are not what the
    /// scene asks for (docs/physics.md §3). 0.1 is the upper end of the 5–10 % band of the
    /// explicit codes' quasi-static guidance; `max_ke_ie_ratio` in the summary reports the run
    /// against the stricter 0.05 bar.
    #[serde(default = "d_max_ke_ie")]
    pub max_ke_ie_ratio: Option<f64>,
    /// The largest share of the work put in (E₀ + W, the energy audit's) by which kinetic
    /// plus internal energy and friction heat may exceed it (default 0.1; `None` switches the
    /// check off); checked after the punch's ramp. A sample above it stops the run with a
    /// diagnostic (quantity `energy`, the body with the most internal energy): the time
    /// integration is making energy. The audit's `balanced` reports the run against 5 %.
    #[serde(default = "d_max_energy_created")]
    pub max_energy_created: Option<f64>,
}

fn d_max_energy_created() -> Option<f64> {
    Some(DEFAULT_MAX_ENERGY_CREATED)
}

/// The default of [`RunSpec::max_energy_created`].
pub const DEFAULT_MAX_ENERGY_CREATED: f64 = 0.1;

fn d_max_ke_ie() -> Option<f64> {
    Some(DEFAULT_MAX_KE_IE)
}

/// The default of [`RunSpec::max_ke_ie_ratio`].
pub const DEFAULT_MAX_KE_IE: f64 = 0.1;

/// What is written.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// Interval between particle frames, s (`None`: first and last frame only).
    #[serde(default)]
    pub frame_interval: Option<f64>,
    /// Interval between time-series samples, s (`None`: every step).
    #[serde(default)]
    pub series_interval: Option<f64>,
    /// Field maps (PNG, `DIR/maps/<field>_NNNNN.png`) rendered from the written frames after
    /// the run: frame columns such as `eq_strain`, `damage`, `pressure`, `seq`, `body`, or
    /// `speed` (see [`crate::render::MAP_FIELDS`]).
    #[serde(default)]
    pub maps: Vec<String>,
    /// Which frames get maps (`Last` by default, `All`, or `Frames([0, 5])`).
    #[serde(default)]
    pub map_frames: MapFrames,
    /// Zoom window of the maps and animations, (x0, x1, y0, y1) in m.
    #[serde(default)]
    pub map_window: Option<(f64, f64, f64, f64)>,
    /// Fields animated over all frames (GIF, `DIR/maps/<field>.gif`).
    #[serde(default)]
    pub animations: Vec<String>,
    /// Curves (PNG, `DIR/curves/`): strain and damage at the probes, punch force against
    /// stroke, energies against time.
    #[serde(default)]
    pub curves: bool,
    /// ParaView files (`DIR/vtk/frames.pvd` and a `.vtp` per frame).
    #[serde(default)]
    pub vtk: bool,
}

/// The frames that get maps ([`OutputSpec::maps`]).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum MapFrames {
    /// The last frame (the end of the run).
    #[default]
    Last,
    /// Every frame.
    All,
    /// These frame numbers (those the run did not write are left out).
    Frames(Vec<usize>),
}

/// The punch and its speed program (docs/physics.md §3, quasi-static scaling).
///
/// The punch is a row of boundary particles across the entry channel just above the highest
/// body particle, moving along the entry direction with v(t) = v_sim·½(1 − cos(πt/t_r)) for
/// t < t_r, then v_sim. The run ends when the punch has travelled `stroke`. The Johnson-Cook
/// rate terms see the physical rate: the simulated strain rate divided by S = v_sim/v_phys.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PunchSpec {
    /// Physical (press) speed, m/s (paper: 1 mm/s bare, 4 mm/min canned).
    pub physical_speed: f64,
    /// Simulated speed v_sim, m/s.
    pub simulated_speed: f64,
    /// Ramp time t_r, s.
    pub ramp_time: f64,
    /// Stroke at which the run ends, m.
    pub stroke: f64,
    /// Layers of punch particles.
    #[serde(default = "one_u32")]
    pub layers: u32,
}

impl PunchSpec {
    /// Displacement after time t, m.
    pub fn displacement(&self, t: f64) -> f64 {
        let (v, tr) = (self.simulated_speed, self.ramp_time);
        if tr > 0.0 && t < tr {
            v * (0.5 * t
                - tr / (2.0 * std::f64::consts::PI) * (std::f64::consts::PI * t / tr).sin())
        } else {
            v * (t - 0.5 * tr)
        }
    }

    /// Speed at time t, m/s.
    pub fn speed(&self, t: f64) -> f64 {
        let (v, tr) = (self.simulated_speed, self.ramp_time);
        if tr > 0.0 && t < tr {
            v * 0.5 * (1.0 - (std::f64::consts::PI * t / tr).cos())
        } else {
            v
        }
    }

    /// Time at which the stroke is reached, s.
    pub fn stroke_time(&self) -> f64 {
        self.stroke / self.simulated_speed + 0.5 * self.ramp_time
    }

    /// Quasi-static time scale S = v_sim / v_phys.
    pub fn time_scale(&self) -> f64 {
        self.simulated_speed / self.physical_speed
    }
}

/// Probes P1..Pn (the paper's "major deformation area"): `count` points along the exit
/// direction at distances `first`..`last` (m) from the inner corner, at `lateral` × channel
/// width from the exit channel's inner wall toward the outer wall. Each probe reports the mean
/// equivalent plastic strain and damage of the valid particles of `body` within `radius` of
/// the point in the final state.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProbeSpec {
    /// Body sampled.
    pub body: String,
    /// Number of probes.
    pub count: u32,
    /// Distance of P1 from the inner corner along the exit direction, m.
    pub first: f64,
    /// Distance of the last probe, m.
    pub last: f64,
    /// Lateral position as a fraction of the channel width from the inner wall (0.5: centre).
    pub lateral: f64,
    /// Sampling radius, m.
    pub radius: f64,
}

/// A point tracked in the time series: the particle nearest `at` at the start.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackedPoint {
    /// Name; series columns `<name>_x`, `<name>_y`, `<name>_vx`, `<name>_vy`.
    pub name: String,
    /// Position (x, y), m.
    pub at: (f64, f64),
}

/// A component of a particle's state.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub enum Quantity {
    /// x position, m.
    X,
    /// y position, m.
    Y,
    /// x velocity, m/s.
    Vx,
    /// y velocity, m/s.
    Vy,
    /// Total stress σ_xx = −P + τ_xx, Pa.
    Sxx,
    /// Total stress σ_yy, Pa.
    Syy,
    /// Shear stress σ_xy, Pa.
    Sxy,
    /// Pressure, Pa.
    Pressure,
    /// von Mises stress, Pa.
    Seq,
    /// Equivalent plastic strain.
    EqStrain,
    /// Damage.
    Damage,
}

/// A measurement written to `summary.json` → `measured.<name>`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Measure {
    /// Oscillation period of a tracked point's coordinate, s: twice the mean spacing of
    /// successive crossings of its initial value (linear interpolation between samples).
    Period {
        /// Key in `measured`.
        name: String,
        /// Tracked point name.
        point: String,
        /// `X` or `Y`.
        axis: Quantity,
    },
    /// Half the peak-to-peak excursion of a tracked point's coordinate over the first
    /// period (or the whole run if shorter), m.
    Amplitude {
        /// Key in `measured`.
        name: String,
        /// Tracked point name.
        point: String,
        /// `X` or `Y`.
        axis: Quantity,
    },
    /// Time average over `window` (s) of the spatial mean of `quantity` × `scale` over the
    /// valid particles inside `region` at each sample.
    RegionMean {
        /// Key in `measured`.
        name: String,
        /// Region.
        region: Rect,
        /// Quantity.
        quantity: Quantity,
        /// Factor (e.g. −1 to report compression as positive).
        scale: f64,
        /// Time window (t0, t1), s.
        window: (f64, f64),
    },
    /// Statistics (median, p90, p99, max, count) of `quantity` over the final state's valid
    /// particles of `body` in the die's exit channel between `behind_head.0` and
    /// `behind_head.1` (m) behind the extrudate's head (its farthest particle along the exit
    /// direction), by thirds of the section: `floor` (outer wall), `middle`, `inner` (inner
    /// wall), and `all`. The steady window of a pass, head transient excluded.
    ExitSection {
        /// Key in `measured`.
        name: String,
        /// Body name.
        body: String,
        /// Quantity.
        quantity: Quantity,
        /// (nearer, farther) distance behind the head, m.
        behind_head: (f64, f64),
    },
    /// The stress state on the die's shear plane (inner corner to outer corner) over the
    /// time window (s): at each sample, per body, the medians over its valid particles
    /// within `half_width` (m) of the plane of σ_m = −P, η = σ_m/σ_eq, σ₁/σ_eq (σ₁ the
    /// largest principal stress, σ_zz included) and σ_eq; then their means over the
    /// samples. Beside them, the exit block's force balance (docs/physics.md §5.1):
    /// σ_m = −Σ_b f_b σ_eq,b/√3, f_b the body's share of the particles on the plane.
    ShearPlane {
        /// Key in `measured`.
        name: String,
        /// Time window (t0, t1), s.
        window: (f64, f64),
        /// Half-width of the band around the plane, m.
        half_width: f64,
    },
}

impl Measure {
    /// The key the measurement is stored under.
    pub fn name(&self) -> &str {
        match self {
            Measure::Period { name, .. }
            | Measure::Amplitude { name, .. }
            | Measure::RegionMean { name, .. }
            | Measure::ExitSection { name, .. }
            | Measure::ShearPlane { name, .. } => name,
        }
    }
}

/// A scene together with where it came from.
#[derive(Clone, Debug)]
pub struct LoadedScene {
    /// The scene.
    pub scene: Scene,
    /// File name used in messages.
    pub file: String,
    /// Source text (for locating fields in messages).
    pub text: String,
    /// Resolved materials by name.
    pub materials: BTreeMap<String, MaterialSpec>,
}

fn ron_options() -> ron::Options {
    ron::Options::default().with_default_extension(
        ron::extensions::Extensions::IMPLICIT_SOME
            | ron::extensions::Extensions::UNWRAP_VARIANT_NEWTYPES,
    )
}

/// Read and validate a scene file.
pub fn load_file(path: &Path) -> Result<LoadedScene, SceneError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| SceneError::Io {
        file: file.clone(),
        message: e.to_string(),
    })?;
    load_str(&text, &file, &[])
}

/// Parse scene text, apply `--set` overrides, validate.
pub fn load_str(
    text: &str,
    file: &str,
    overrides: &[(String, String)],
) -> Result<LoadedScene, SceneError> {
    let mut scene: Scene =
        ron_options()
            .from_str(text)
            .map_err(|e: ron::error::SpannedError| SceneError::Parse {
                file: file.to_string(),
                line: e.span.start.line,
                col: e.span.start.col,
                message: e.code.to_string(),
            })?;
    for (k, v) in overrides {
        scene = apply_override(&scene, k, v)?;
    }
    let materials = validate(&scene).map_err(|e| located(e, file, text, !overrides.is_empty()))?;
    Ok(LoadedScene {
        scene,
        file: file.to_string(),
        text: text.to_string(),
        materials,
    })
}

/// Parse `key=value`.
pub fn parse_override(s: &str) -> Result<(String, String), SceneError> {
    match s.split_once('=') {
        Some((k, v)) if !k.trim().is_empty() => Ok((k.trim().to_string(), v.trim().to_string())),
        _ => Err(SceneError::Override {
            key: s.to_string(),
            value: String::new(),
            message: "expected PATH=VALUE, e.g. numerics.dx=0.0005".into(),
        }),
    }
}

/// An enum variant with its data written as in a scene file, `Name(field: value, ...)` or
/// `Name(value)`, in the scene's JSON form `{"Name": {...}}` / `{"Name": value}`: RON read into
/// JSON keeps the fields but drops the variant's name.
fn variant_value(value: &str) -> Option<serde_json::Value> {
    let v = value.trim();
    let open = v.find('(')?;
    let name = v[..open].trim();
    if !v.ends_with(')')
        || !name.starts_with(|c: char| c.is_ascii_uppercase())
        || !name.chars().all(|c| c.is_alphanumeric() || c == '_')
    {
        return None;
    }
    let inner: serde_json::Value = ron_options().from_str(&v[open..]).ok()?;
    let inner = match inner {
        serde_json::Value::Array(mut a) if a.len() == 1 => a.remove(0),
        x => x,
    };
    Some(serde_json::json!({ name: inner }))
}

/// Apply one dotted-path override to a scene.
pub fn apply_override(scene: &Scene, key: &str, value: &str) -> Result<Scene, SceneError> {
    let err = |m: String| SceneError::Override {
        key: key.to_string(),
        value: value.to_string(),
        message: m,
    };
    let mut root = serde_json::to_value(scene).map_err(|e| err(e.to_string()))?;
    let new: serde_json::Value = serde_json::from_str(value)
        .ok()
        .or_else(|| variant_value(value))
        .or_else(|| ron_options().from_str::<serde_json::Value>(value).ok())
        .unwrap_or_else(|| serde_json::Value::String(value.to_string()));
    // RON reads a bare identifier (a unit enum variant such as the axis `X`) as a unit value;
    // the scene's JSON form spells such variants as strings.
    let word = value.trim();
    let bare = !word.is_empty()
        && word != "null"
        && word.chars().all(|c| c.is_alphanumeric() || c == '_')
        && !word.starts_with(|c: char| c.is_ascii_digit());
    let new = match new {
        serde_json::Value::Null if bare => serde_json::Value::String(word.to_string()),
        v => v,
    };
    let mut cur = &mut root;
    let parts: Vec<&str> = key.split('.').collect();
    for (depth, part) in parts.iter().enumerate() {
        let here = parts[..depth].join(".");
        cur = match cur {
            serde_json::Value::Object(map) => {
                if !map.contains_key(*part) {
                    let known: Vec<&String> = map.keys().collect();
                    return Err(err(format!(
                        "no field `{part}` under `{here}`; known: {known:?}"
                    )));
                }
                map.get_mut(*part).expect("checked")
            }
            serde_json::Value::Array(items) => {
                let idx = match part.parse::<usize>() {
                    Ok(i) => i,
                    Err(_) => items
                        .iter()
                        .position(|it| it.get("name").and_then(|n| n.as_str()) == Some(part))
                        .ok_or_else(|| err(format!("no item named `{part}` in `{here}`")))?,
                };
                let n = items.len();
                items
                    .get_mut(idx)
                    .ok_or_else(|| err(format!("index {idx} out of range: `{here}` has {n}")))?
            }
            _ => {
                return Err(err(format!(
                    "`{here}` is a value, it has no field `{part}`"
                )));
            }
        };
    }
    *cur = new;
    serde_json::from_value(root).map_err(|e| err(e.to_string()))
}

/// Best-effort line of a dotted field path in the source text (1-based): the line of its
/// deepest part found in order (a library material's fields are not in the file: the
/// entry's line); 0 if not even the first part is there.
fn locate(text: &str, field: &str) -> usize {
    let mut pos = 0usize;
    let mut found = false;
    for part in field.split('.') {
        let name = part.split('[').next().unwrap_or(part);
        if name.parse::<usize>().is_ok() {
            continue;
        }
        let pat = format!("{name}:");
        let quoted = format!("\"{name}\"");
        match text[pos..].find(&pat).or_else(|| text[pos..].find(&quoted)) {
            Some(off) => {
                pos += off;
                found = true;
            }
            None => break,
        }
    }
    if found {
        text[..pos].matches('\n').count() + 1
    } else {
        0
    }
}

/// The refusal `e` with its file and line.
fn located(e: Invalid, file: &str, text: &str, overridden: bool) -> SceneError {
    SceneError::Invalid {
        file: if overridden {
            format!("{file} (after --set)")
        } else {
            file.to_string()
        },
        line: locate(text, &e.field),
        field: e.field,
        value: e.value,
        allowed: e.allowed,
    }
}

/// A rectangle with finite corners and min < max in x and y.
fn check_rect(field: &str, r: &Rect) -> Result<(), Invalid> {
    let vals = [r.min.0, r.min.1, r.max.0, r.max.1];
    ensure(
        vals.iter().all(|v| v.is_finite()) && r.min.0 < r.max.0 && r.min.1 < r.max.1,
        field,
        format!("{r:?}"),
        "finite corners with min < max in x and y",
    )
}

/// Checks a parsed scene (the idiom of [`crate::error`]) and resolves its materials. The
/// parts run in the order of the file: numerics, run and output, materials, bodies,
/// boundaries, die and punch, probes, measurements.
fn validate(scene: &Scene) -> Result<BTreeMap<String, MaterialSpec>, Invalid> {
    check_numerics(&scene.numerics)?;
    // Ghost walls keep a row's reactions in four slots (systems/ghost.rs).
    let walls =
        scene.boundaries.len() + scene.die.is_some() as usize + scene.punch.is_some() as usize;
    ensure(
        scene.numerics.wall_model != WallModel::Ghost || walls <= 4,
        "numerics.wall_model",
        format!("Ghost with {walls} boundaries (boundaries, die and punch)"),
        "Ghost with at most 4 boundaries, or Penalty",
    )?;
    range("run.end_time", scene.run.end_time, 0.0, 1e6, false)?;
    if let Some(k) = scene.run.max_energy_created {
        range("run.max_energy_created", k, 0.0, 1e6, false)?;
    }
    if let Some(k) = scene.run.max_ke_ie_ratio {
        range("run.max_ke_ie_ratio", k, 0.0, 1e6, false)?;
    }
    check_output(&scene.output)?;
    let materials = check_materials(&scene.materials)?;
    check_bodies(scene, &materials)?;
    check_boundaries(scene)?;
    let die = check_die_and_punch(scene)?;
    check_layout(scene, die.as_ref())?;
    check_probes(scene)?;
    check_measures(scene)?;
    Ok(materials)
}

/// Every numerical parameter within its range.
fn check_numerics(n: &Numerics) -> Result<(), Invalid> {
    for (field, v, lo, hi, incl_lo) in [
        ("numerics.dx", n.dx, 0.0, 1.0, false),
        ("numerics.h_over_dx", n.h_over_dx, 1.0, 3.0, true),
        ("numerics.cfl", n.cfl, 0.0, 1.0, false),
        ("numerics.alpha", n.alpha, 0.0, 10.0, true),
        ("numerics.beta", n.beta, 0.0, 10.0, true),
        ("numerics.art_stress_eps", n.art_stress_eps, 0.0, 1.0, true),
        ("numerics.art_stress_n", n.art_stress_n, 1.0, 12.0, true),
        ("numerics.skin_over_dx", n.skin_over_dx, 0.0, 2.0, true),
        (
            "numerics.density_diffusion",
            n.density_diffusion,
            0.0,
            1.0,
            true,
        ),
        (
            "numerics.damage_smoothing",
            n.damage_smoothing,
            0.0,
            1.0,
            true,
        ),
        (
            "numerics.damage_time_window",
            n.damage_time_window,
            0.0,
            1.0,
            true,
        ),
    ] {
        range(field, v, lo, hi, incl_lo)?;
    }
    ensure(
        !(n.body_interface == BodyInterface::Bonded && n.gradient_correction),
        "numerics.gradient_correction",
        n.gradient_correction,
        "false with numerics.body_interface = Bonded",
    )?;
    ensure(
        !(n.wall_model == WallModel::Ghost && n.gradient_correction),
        "numerics.gradient_correction",
        n.gradient_correction,
        "false with numerics.wall_model = Ghost",
    )?;
    if let Some(r) = n.ghost_wall_range_over_dx {
        range("numerics.ghost_wall_range_over_dx", r, 0.05, 2.0, true)?;
    }
    range(
        "numerics.ghost_corner_taper_over_dx",
        n.ghost_corner_taper_over_dx,
        0.0,
        20.0,
        true,
    )?;
    for (field, v, lo, hi, incl_lo) in [
        ("numerics.wall_penalty", n.wall_penalty, 0.0, 100.0, false),
        ("numerics.debris_damping", n.debris_damping, 0.0, 2.0, true),
        ("numerics.wall_friction", n.wall_friction, 0.0, 2.0, true),
        ("numerics.body_friction", n.body_friction, 0.0, 2.0, true),
        (
            "numerics.wall_range_over_dx",
            n.wall_range_over_dx,
            0.1,
            2.0,
            true,
        ),
        (
            "numerics.dt_collapse_fraction",
            n.dt_collapse_fraction,
            0.0,
            1.0,
            false,
        ),
    ] {
        range(field, v, lo, hi, incl_lo)?;
    }
    Ok(())
}

/// The intervals, and the fields of `output.maps` and `output.animations` are frame fields;
/// the window is a finite box.
fn check_output(out: &OutputSpec) -> Result<(), Invalid> {
    if let Some(fi) = out.frame_interval {
        range("output.frame_interval", fi, 0.0, 1e6, false)?;
    }
    if let Some(si) = out.series_interval {
        range("output.series_interval", si, 0.0, 1e6, false)?;
    }
    let names = crate::render::map_field_names();
    for (key, list) in [
        ("output.maps", &out.maps),
        ("output.animations", &out.animations),
    ] {
        for (k, f) in list.iter().enumerate() {
            ensure(
                names.contains(&f.as_str()),
                &format!("{key}.{k}"),
                format!("{f:?}"),
                format!("a frame field: {}", names.join(", ")),
            )?;
        }
    }
    if let Some((x0, x1, y0, y1)) = out.map_window {
        ensure(
            [x0, x1, y0, y1].iter().all(|v| v.is_finite()) && x0 < x1 && y0 < y1,
            "output.map_window",
            format!("({x0}, {x1}, {y0}, {y1})"),
            "(x0, x1, y0, y1) in m, finite, with x0 < x1 and y0 < y1",
        )?;
    }
    Ok(())
}

/// Each material resolved (a library name or a custom set) and checked by
/// [`materials::validate`].
fn check_materials(
    entries: &BTreeMap<String, MaterialEntry>,
) -> Result<BTreeMap<String, MaterialSpec>, Invalid> {
    let mut materials = BTreeMap::new();
    for (name, entry) in entries {
        let field = format!("materials.{name}");
        let spec = match entry {
            MaterialEntry::Library(lib) => {
                let spec = materials::lookup(lib).ok_or_else(|| {
                    Invalid::new(&field, lib, "a library material (see `ecap-ecs materials`)")
                })?;
                // The entry's line; the library's own values are not in the file.
                materials::validate(&spec).map_err(|e| {
                    Invalid::new(
                        &field,
                        format!("Library({lib:?})"),
                        format!("the library entry is refused: {}", Invalid::from(e)),
                    )
                })?;
                spec
            }
            MaterialEntry::Custom(spec) => {
                materials::validate(spec).map_err(|e| Invalid::from(e).under(&field))?;
                spec.clone()
            }
        };
        materials.insert(name.clone(), spec);
    }
    Ok(materials)
}

/// Bodies: unique names, known materials, well-formed shapes, clamps and initial velocities.
fn check_bodies(scene: &Scene, materials: &BTreeMap<String, MaterialSpec>) -> Result<(), Invalid> {
    ensure(
        !scene.bodies.is_empty(),
        "bodies",
        "[]",
        "at least one body",
    )?;
    let mut names = std::collections::BTreeSet::new();
    for (i, b) in scene.bodies.iter().enumerate() {
        let f = format!("bodies.{i}");
        ensure(
            names.insert(b.name.as_str()),
            &format!("{f}.name"),
            &b.name,
            "a unique body name",
        )?;
        let known: Vec<&String> = materials.keys().collect();
        ensure(
            materials.contains_key(&b.material),
            &format!("{f}.material"),
            &b.material,
            format!("one of the scene's materials {known:?}"),
        )?;
        check_shape(&format!("{f}.shape"), &b.shape)?;
        for (k, r) in b.fixed.iter().enumerate() {
            check_rect(&format!("{f}.fixed.{k}"), r)?;
        }
        if let InitialVelocity::CantileverMode1 { length, kl, .. } = &b.velocity {
            range(&format!("{f}.velocity.length"), *length, 0.0, 1e3, false)?;
            range(&format!("{f}.velocity.kl"), *kl, 0.0, 100.0, false)?;
        }
    }
    Ok(())
}

/// A shape with finite, positive sizes.
fn check_shape(f: &str, shape: &Shape) -> Result<(), Invalid> {
    match shape {
        Shape::Rectangle(r) => check_rect(f, r),
        Shape::RectangleWithHole { outer, hole } => {
            check_rect(&format!("{f}.outer"), outer)?;
            check_rect(&format!("{f}.hole"), hole)?;
            ensure(
                outer.contains(hole.min.0, hole.min.1) && outer.contains(hole.max.0, hole.max.1),
                &format!("{f}.hole"),
                format!("{hole:?}"),
                "a hole inside the outer rectangle",
            )
        }
        Shape::Annulus {
            centre,
            inner_radius,
            outer_radius,
        } => {
            ensure(
                centre.0.is_finite() && centre.1.is_finite(),
                &format!("{f}.centre"),
                format!("{centre:?}"),
                "a finite point (m)",
            )?;
            range(&format!("{f}.inner_radius"), *inner_radius, 0.0, 1e3, true)?;
            ensure(
                *outer_radius > *inner_radius && outer_radius.is_finite(),
                &format!("{f}.outer_radius"),
                outer_radius,
                "a finite radius larger than inner_radius",
            )
        }
    }
}

/// At most this many body particles in a scene (and as many boundary particles): a larger
/// count is a `numerics.dx` far too fine for the shapes.
pub const MAX_PARTICLES: f64 = 1e7;

/// The layout checked before a run: no body or boundary of more than [`MAX_PARTICLES`], every
/// body at least one particle across (also each wall of a can), no two bodies
/// overlapping, every body inside the die's channel and clear of the plain boundaries, and a
/// punch that starts inside the die and stops above its outer corner.
fn check_layout(scene: &Scene, die: Option<&crate::die::DieGeometry>) -> Result<(), Invalid> {
    let dx = scene.numerics.dx;
    let mut xs: Vec<Vec<DVec2>> = Vec::with_capacity(scene.bodies.len());
    let mut count = 0.0;
    for (i, b) in scene.bodies.iter().enumerate() {
        let f = format!("bodies.{i}.shape");
        let (lo, hi) = b.shape.bounds();
        count += ((hi.0 - lo.0) / dx) * ((hi.1 - lo.1) / dx);
        ensure(
            count <= MAX_PARTICLES,
            &f,
            format!("{:?}", b.shape),
            format!(
                "at most {MAX_PARTICLES:e} particles in all bodies at numerics.dx = {dx} (a coarser dx or smaller shapes)"
            ),
        )?;
        let pts = lattice(&b.shape, dx);
        ensure(
            !pts.is_empty(),
            &f,
            format!("{:?}", b.shape),
            format!("a shape at least numerics.dx = {dx} across (one particle)"),
        )?;
        check_can_walls(&f, &b.shape, &pts, dx)?;
        xs.push(pts);
    }
    for (i, a) in scene.bodies.iter().enumerate() {
        for (j, b) in scene.bodies.iter().enumerate() {
            if i == j {
                continue;
            }
            if let Some(p) = xs[i].iter().find(|p| b.shape.covers(**p)) {
                return Err(Invalid::new(
                    format!("bodies.{i}.shape"),
                    format!("{:?}", a.shape),
                    format!(
                        "bodies that do not overlap: its particle at ({}, {}) lies inside body `{}`",
                        p.x, p.y, b.name
                    ),
                ));
            }
        }
    }
    check_clear_of_boundaries(scene, &xs)?;
    if let (Some(d), Some(g)) = (&scene.die, die) {
        for (i, b) in scene.bodies.iter().enumerate() {
            if let Some(p) = xs[i].iter().find(|p| g.signed_distance(**p) < 0.25 * dx) {
                return Err(Invalid::new(
                    format!("bodies.{i}.shape"),
                    format!("{:?}", b.shape),
                    format!(
                        "a body inside the die's channel, every particle at least dx/4 from the walls: its particle at ({}, {}) is {} m from them",
                        p.x,
                        p.y,
                        g.signed_distance(*p)
                    ),
                ));
            }
        }
        if let Some(p) = &scene.punch {
            let all: Vec<DVec2> = xs.concat();
            let y = g.punch_start_y(&all, scene.numerics.wall_range_over_dx * dx);
            ensure(
                y.is_finite(),
                "punch",
                "(set)",
                "a body in the die's entry channel (x in [-channel_width, 0]): the punch rests on it",
            )?;
            ensure(
                y <= d.entry_length,
                "punch",
                format!("starting at y = {y} m"),
                format!(
                    "a punch inside the die: the bodies' top in the entry channel below die.entry_length = {} m",
                    d.entry_length
                ),
            )?;
            ensure(
                y - p.stroke > g.outer_corner.y,
                "punch.stroke",
                p.stroke,
                format!(
                    "a stroke that ends above the die's outer corner: < {} m (the punch starts at y = {y} m)",
                    y - g.outer_corner.y
                ),
            )?;
        }
    }
    Ok(())
}

/// Each wall of a can holds at least one row of particles at `dx` (a wall of thickness 0 is
/// an open side).
fn check_can_walls(f: &str, shape: &Shape, pts: &[DVec2], dx: f64) -> Result<(), Invalid> {
    let Shape::RectangleWithHole { outer, hole } = shape else {
        return Ok(());
    };
    let band = |min: (f64, f64), max: (f64, f64)| Rect { min, max };
    let walls = [
        ("left", band(outer.min, (hole.min.0, outer.max.1))),
        ("right", band((hole.max.0, outer.min.1), outer.max)),
        ("bottom", band(outer.min, (outer.max.0, hole.min.1))),
        ("top", band((outer.min.0, hole.max.1), outer.max)),
    ];
    for (side, r) in walls {
        let thickness = (r.max.0 - r.min.0).min(r.max.1 - r.min.1);
        ensure(
            thickness <= 0.0 || pts.iter().any(|p| r.contains(p.x, p.y)),
            &format!("{f}.hole"),
            format!("{hole:?}"),
            format!(
                "a can whose walls hold a particle across at numerics.dx = {dx}: the {side} wall, {thickness} m thick, holds none (a finer dx, or a thicker wall)"
            ),
        )?;
    }
    Ok(())
}

/// No body particle on a plain boundary's segment or among its layers, and no boundary of more than
/// [`MAX_PARTICLES`].
fn check_clear_of_boundaries(scene: &Scene, xs: &[Vec<DVec2>]) -> Result<(), Invalid> {
    let dx = scene.numerics.dx;
    for (i, bd) in scene.boundaries.iter().enumerate() {
        let mut count = 0.0;
        for (k, (a, b)) in bd.segments.iter().enumerate() {
            let f = format!("boundaries.{i}.segments.{k}");
            let (a, b) = (DVec2::new(a.0, a.1), DVec2::new(b.0, b.1));
            count += (b - a).length() / dx * f64::from(bd.layers);
            ensure(
                count <= MAX_PARTICLES,
                &f,
                format!("{:?}", (a, b)),
                format!("at most {MAX_PARTICLES:e} particles in a boundary at numerics.dx = {dx}"),
            )?;
            let depth = f64::from(bd.layers) * dx;
            for (j, body) in scene.bodies.iter().enumerate() {
                if let Some(p) = xs[j].iter().find(|p| behind_or_on(**p, a, b, depth, dx)) {
                    return Err(Invalid::new(
                        f,
                        format!("{:?}", ((a.x, a.y), (b.x, b.y))),
                        format!(
                            "a boundary clear of the bodies (material on the left of each segment, dx/4 away): body `{}` has a particle at ({}, {}) on it or behind it",
                            body.name, p.x, p.y
                        ),
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Whether `p` lies on the wall a–b (closer than dx/4) or in its particle layers (up to
/// `depth` behind it, on the right of a→b).
fn behind_or_on(p: DVec2, a: DVec2, b: DVec2, depth: f64, dx: f64) -> bool {
    let t = b - a;
    let len = t.length();
    let s = (p - a).dot(t) / (len * len);
    let q = a + s.clamp(0.0, 1.0) * t;
    if p.distance(q) < 0.25 * dx {
        return true;
    }
    // Signed distance, positive on the material (left) side.
    let d = t.perp_dot(p - a) / len;
    (0.0..=1.0).contains(&s) && d < 0.25 * dx && d > -depth
}

/// Boundaries: names unique among bodies and boundaries, 1–8 layers, segments of finite,
/// non-zero length.
fn check_boundaries(scene: &Scene) -> Result<(), Invalid> {
    let mut names: std::collections::BTreeSet<&str> =
        scene.bodies.iter().map(|b| b.name.as_str()).collect();
    for (i, bd) in scene.boundaries.iter().enumerate() {
        let f = format!("boundaries.{i}");
        ensure(
            names.insert(bd.name.as_str()),
            &format!("{f}.name"),
            &bd.name,
            "a name unique among bodies and boundaries",
        )?;
        ensure(
            (1..=8).contains(&bd.layers),
            &format!("{f}.layers"),
            bd.layers,
            "allowed 1..=8",
        )?;
        for (k, (a, b)) in bd.segments.iter().enumerate() {
            let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
            ensure(
                len.is_finite() && len >= 1e-12,
                &format!("{f}.segments.{k}"),
                format!("{:?}", (a, b)),
                "a segment of finite, non-zero length",
            )?;
        }
    }
    Ok(())
}

/// The die ([`crate::die::build_die`] checks its own parameters against `numerics.dx`) and
/// the punch, which needs a die.
fn check_die_and_punch(scene: &Scene) -> Result<Option<crate::die::DieGeometry>, Invalid> {
    let die = match &scene.die {
        Some(d) => Some(crate::die::build_die(d, scene.numerics.dx)?),
        None => None,
    };
    let Some(p) = &scene.punch else {
        return Ok(die);
    };
    ensure(
        scene.die.is_some(),
        "punch",
        "(set)",
        "a punch needs a `die`",
    )?;
    range("punch.physical_speed", p.physical_speed, 0.0, 1e4, false)?;
    range(
        "punch.simulated_speed",
        p.simulated_speed,
        p.physical_speed,
        1e3,
        true,
    )?;
    range("punch.ramp_time", p.ramp_time, 0.0, 1e3, true)?;
    range("punch.stroke", p.stroke, 0.0, 10.0, false)?;
    // The ramp covers v_sim·t_r/2; it must end within the stroke, or the run ends inside the
    // ramp, where KE/IE is not watched, and the stroke's end time (`stroke_time`) assumes the
    // ramp is over.
    let ramp_travel = 0.5 * p.simulated_speed * p.ramp_time;
    ensure(
        ramp_travel < p.stroke,
        "punch.ramp_time",
        p.ramp_time,
        format!(
            "allowed below 2·stroke/simulated_speed = {:.4e} s: at {} m/s the ramp covers {:.4} m, \
             beyond the stroke of {} m (scale the ramp with the speed)",
            2.0 * p.stroke / p.simulated_speed,
            p.simulated_speed,
            ramp_travel,
            p.stroke
        ),
    )?;
    ensure(
        (1..=8).contains(&p.layers),
        "punch.layers",
        p.layers,
        "allowed 1..=8",
    )?;
    Ok(die)
}

/// Probes sit in a die's exit channel, in a named body.
fn check_probes(scene: &Scene) -> Result<(), Invalid> {
    let Some(p) = &scene.probes else {
        return Ok(());
    };
    ensure(
        scene.die.is_some(),
        "probes",
        "(set)",
        "probes are placed in a `die`'s exit channel",
    )?;
    ensure(
        scene.bodies.iter().any(|b| b.name == p.body),
        "probes.body",
        &p.body,
        "the name of a body",
    )?;
    ensure(
        (1..=1000).contains(&p.count),
        "probes.count",
        p.count,
        "allowed 1..=1000",
    )?;
    range("probes.first", p.first, 0.0, 10.0, true)?;
    range("probes.last", p.last, p.first, 10.0, true)?;
    range("probes.lateral", p.lateral, 0.0, 1.0, true)?;
    range("probes.radius", p.radius, 0.0, 1.0, false)
}

/// A measurement's time window `measure.N.window`: finite, t0 < t1.
fn check_window(f: &str, window: (f64, f64)) -> Result<(), Invalid> {
    ensure(
        window.0 < window.1 && window.0.is_finite() && window.1.is_finite(),
        &format!("{f}.window"),
        format!("{window:?}"),
        "t0 < t1",
    )
}

/// Measurements name tracked points and axes, regions and time windows.
fn check_measures(scene: &Scene) -> Result<(), Invalid> {
    let tracked: std::collections::BTreeSet<&str> =
        scene.tracked.iter().map(|t| t.name.as_str()).collect();
    for (i, m) in scene.measure.iter().enumerate() {
        let f = format!("measure.{i}");
        match m {
            Measure::Period { point, axis, .. } | Measure::Amplitude { point, axis, .. } => {
                ensure(
                    tracked.contains(point.as_str()),
                    &format!("{f}.point"),
                    point,
                    format!("a tracked point {tracked:?}"),
                )?;
                ensure(
                    matches!(axis, Quantity::X | Quantity::Y),
                    &format!("{f}.axis"),
                    format!("{axis:?}"),
                    "X or Y",
                )?;
            }
            Measure::RegionMean { region, window, .. } => {
                check_rect(&format!("{f}.region"), region)?;
                check_window(&f, *window)?;
            }
            Measure::ShearPlane {
                window, half_width, ..
            } => {
                ensure(
                    scene.die.is_some(),
                    &format!("{f}.die"),
                    "none",
                    "a scene with a die (the shear plane is the die's)",
                )?;
                check_window(&f, *window)?;
                ensure(
                    *half_width > 0.0 && half_width.is_finite(),
                    &format!("{f}.half_width"),
                    half_width,
                    "a positive width in m",
                )?;
            }
            Measure::ExitSection {
                body, behind_head, ..
            } => {
                ensure(
                    scene.bodies.iter().any(|b| &b.name == body),
                    &format!("{f}.body"),
                    body,
                    "the name of a body of the scene",
                )?;
                ensure(
                    scene.die.is_some(),
                    &format!("{f}.die"),
                    "none",
                    "a scene with a die (the exit channel is the die's)",
                )?;
                ensure(
                    0.0 <= behind_head.0
                        && behind_head.0 < behind_head.1
                        && behind_head.1.is_finite(),
                    &format!("{f}.behind_head"),
                    format!("{behind_head:?}"),
                    "0 <= nearer < farther, in m",
                )?;
            }
        }
    }
    Ok(())
}

/// Where shipped scenes live in the source tree.
pub fn scenes_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINI: &str = r#"
Scene(
    name: "mini",
    materials: { "steel": Custom(source: "test", density: 7800.0, youngs_modulus: 2e11, poisson_ratio: 0.3) },
    bodies: [ BodySpec(name: "b", material: "steel", shape: Rectangle(min: (0.0, 0.0), max: (0.01, 0.01))) ],
    numerics: Numerics(dx: 0.001),
    run: RunSpec(end_time: 1e-6),
)
"#;

    #[test]
    fn minimal_scene_loads() {
        let s = load_str(MINI, "mini.ron", &[]).unwrap();
        assert_eq!(s.scene.numerics.h_over_dx, 1.5);
    }

    #[test]
    fn unknown_field_names_file_and_line() {
        let bad = MINI.replace(
            "numerics: Numerics(dx: 0.001)",
            "numerics: Numerics(dx: 0.001,\n dxx: 2.0)",
        );
        let e = load_str(&bad, "mini.ron", &[]).unwrap_err().to_string();
        assert!(e.starts_with("mini.ron:"), "{e}");
        assert!(e.contains("dxx"), "{e}");
    }

    #[test]
    fn out_of_range_names_field_value_and_allowed() {
        let bad = MINI.replace("dx: 0.001", "dx: -0.001");
        let e = load_str(&bad, "mini.ron", &[]).unwrap_err().to_string();
        assert!(e.contains("mini.ron:6"), "{e}");
        assert!(
            e.contains("numerics.dx") && e.contains("-0.001") && e.contains("allowed"),
            "{e}"
        );
    }

    #[test]
    fn override_takes_an_enum_variant_with_data_as_written_in_a_scene() {
        let s = load_str(MINI, "mini.ron", &[]).unwrap().scene;
        // A struct variant, a newtype variant, and a unit variant.
        let lib = apply_override(&s, "materials.steel", r#"Library("armco_iron_jc1985")"#).unwrap();
        assert!(
            matches!(&lib.materials["steel"], MaterialEntry::Library(n) if n == "armco_iron_jc1985")
        );
        let die = MINI.replace(
            "numerics:",
            "die: DieSpec(channel_width: 0.02, crossing_angle_deg: 90.0, outer_corner: Sharp, \
             entry_length: 0.05, exit_length: 0.05, wall_layers: 2),\n    numerics:",
        );
        let d: Scene = ron_options().from_str(&die).unwrap();
        let r = apply_override(&d, "die.outer_corner", "Radius(radius: 0.002)").unwrap();
        assert_eq!(
            r.die.as_ref().unwrap().outer_corner,
            crate::die::OuterCorner::Radius { radius: 0.002 }
        );
        let back = apply_override(&r, "die.outer_corner", "Sharp").unwrap();
        assert_eq!(
            back.die.unwrap().outer_corner,
            crate::die::OuterCorner::Sharp
        );
    }

    #[test]
    fn override_sets_value_and_rejects_unknown_path() {
        let ov = vec![("numerics.dx".to_string(), "0.0005".to_string())];
        let s = load_str(MINI, "mini.ron", &ov).unwrap();
        assert_eq!(s.scene.numerics.dx, 0.0005);
        let ov = vec![("bodies.b.material".to_string(), "\"steel\"".to_string())];
        assert!(load_str(MINI, "mini.ron", &ov).is_ok());
        // A unit enum variant given as a bare word.
        let tracked = MINI.replace(
            "run: RunSpec(end_time: 1e-6),",
            "run: RunSpec(end_time: 1e-6),\n tracked: [TrackedPoint(name: \"p\", at: (0.005, 0.005))],\n measure: [Period(name: \"t\", point: \"p\", axis: Y)],",
        );
        let ov = vec![("measure.0.Period.axis".to_string(), "X".to_string())];
        let s = load_str(&tracked, "mini.ron", &ov).unwrap();
        let text = format!("{:?}", s.scene.measure);
        assert!(text.contains("axis: X"), "{text}");
        let ov = vec![("numerics.dz".to_string(), "1".to_string())];
        let e = load_str(MINI, "mini.ron", &ov).unwrap_err().to_string();
        assert!(e.contains("no field `dz`"), "{e}");
        let ov = vec![("numerics.cfl".to_string(), "2.0".to_string())];
        let e = load_str(MINI, "mini.ron", &ov).unwrap_err().to_string();
        assert!(
            e.contains("numerics.cfl") && e.contains("after --set"),
            "{e}"
        );
        let ov = vec![("numerics.wall_friction".to_string(), "-0.1".to_string())];
        let e = load_str(MINI, "mini.ron", &ov).unwrap_err().to_string();
        assert!(
            e.contains("numerics.wall_friction") && e.contains("-0.1") && e.contains("[0, 2]"),
            "{e}"
        );
    }

    #[test]
    fn unknown_material_is_named() {
        let bad = MINI.replace("material: \"steel\"", "material: \"stell\"");
        let e = load_str(&bad, "mini.ron", &[]).unwrap_err().to_string();
        assert!(
            e.contains("stell") && e.contains("bodies.0.material"),
            "{e}"
        );
    }
}
