//! The step schedule: one public [`SphSet`] whose variant order is the pipeline, and a plan
//! that decides from the scene which optional systems run and why.
//!
//! Every system joins exactly one set; the sets are chained once. An extension adds its own
//! systems `.in_set(SphSet::X)` (see [`crate::run::SimulationBuilder::add_systems`]) without
//! editing anything here.

use crate::scene::LoadedScene;
use bevy_ecs::prelude::*;
use bevy_ecs::schedule::{IntoScheduleConfigs, ScheduleLabel, SingleThreadedExecutor};
use bevy_ecs::system::ScheduleSystem;

/// The pipeline of one step, in order: the schedule chains the sets in [`SphSet::ORDER`].
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SphSet {
    /// dt from the CFL and force criteria.
    TimeStep,
    /// Move the punch and other moving boundaries.
    Boundaries,
    /// Neighbour lists and kernel values.
    Neighbors,
    /// Continuity equation (5) and EOS (4).
    Density,
    /// Strain rate (7) and spin (8).
    StrainRate,
    /// Return mapping (15, 16), Jaumann rate (6), artificial stress.
    Constitutive,
    /// Damage (12, 13) and invalidation.
    Damage,
    /// Momentum (17) with artificial viscosity and stress, and the energy equation (18).
    Momentum,
    /// Contact: walls, punch, other bodies.
    Contact,
    /// Lennard-Jones repulsion of invalid particles (19).
    Repulsion,
    /// Terms an extension adds to the energy equation (adiabatic heating, say): empty in the
    /// core, whose de/dt is complete after `Momentum` (see [`crate::systems::momentum`]).
    Energy,
    /// Leap-frog update.
    Integrate,
    /// Blow-up checks.
    Diagnostics,
}

impl SphSet {
    /// All sets in pipeline order: the one place the order is written ([`empty_schedule`]
    /// chains them, [`plan`] sorts by it).
    pub const ORDER: [SphSet; 13] = [
        SphSet::TimeStep,
        SphSet::Boundaries,
        SphSet::Neighbors,
        SphSet::Density,
        SphSet::StrainRate,
        SphSet::Constitutive,
        SphSet::Damage,
        SphSet::Momentum,
        SphSet::Contact,
        SphSet::Repulsion,
        SphSet::Energy,
        SphSet::Integrate,
        SphSet::Diagnostics,
    ];
}

/// The label of the step schedule.
#[derive(ScheduleLabel, Debug, Clone, PartialEq, Eq, Hash)]
pub struct SphStep;

/// One system the plan puts on the schedule.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PlannedSystem {
    /// System name (the function name in `systems/`).
    pub name: &'static str,
    /// Its set.
    pub set: SphSet,
    /// Why an optional system is on (`None` for systems every scene runs).
    pub reason: Option<String>,
    /// How it goes on the schedule.
    #[serde(skip)]
    pub add: AddSystem,
}

/// Puts a system on a schedule: `add(schedule, set, profile)` adds it to `set` with its
/// order inside the set, and with `profile = Some(k)` as slot k of a profiled schedule
/// (see [`add_planned`]).
pub type AddSystem = fn(&mut Schedule, SphSet, Option<usize>);

/// A system the plan can choose: its name, its set and how it is added, side by side.
#[derive(Clone, Copy)]
struct Step {
    name: &'static str,
    set: SphSet,
    add: AddSystem,
}

impl Step {
    /// On the plan for every scene.
    fn core(self) -> PlannedSystem {
        self.planned(None)
    }

    /// On the plan because of `reason`.
    fn on(self, reason: impl Into<String>) -> PlannedSystem {
        self.planned(Some(reason.into()))
    }

    fn planned(self, reason: Option<String>) -> PlannedSystem {
        PlannedSystem {
            name: self.name,
            set: self.set,
            reason,
            add: self.add,
        }
    }
}

/// The systems of the step, each written once: `step!(CONST, "name", Set, system)` is the
/// system (with its `.before(...)`/`.after(...)` order inside the set) in `SphSet::Set`,
/// named `name` in the plan, the profile and `ecap-ecs schedule`.
mod steps {
    use super::{SphSet, Step, add_one};
    use crate::systems::*;
    use bevy_ecs::prelude::*;

    macro_rules! step {
        ($c:ident, $name:literal, $set:ident, $sys:expr) => {
            pub(super) const $c: Step = Step {
                name: $name,
                set: SphSet::$set,
                add: |s, set, pr| add_one(s, $sys, set, pr),
            };
        };
    }

    step!(TIME_STEP, "time_step", TimeStep, time_step::time_step);
    step!(
        MOVE_BOUNDARIES,
        "move_boundaries",
        Boundaries,
        boundaries::move_boundaries
    );
    step!(
        REORDER,
        "reorder",
        Neighbors,
        reorder::reorder.before(neighbors::neighbors)
    );
    step!(NEIGHBORS, "neighbors", Neighbors, neighbors::neighbors);
    step!(
        GHOST_IMAGES,
        "ghost_images",
        Neighbors,
        ghost::ghost_images.after(neighbors::neighbors)
    );
    step!(DENSITY, "density", Density, density::density);
    step!(
        STRAIN_RATE,
        "strain_rate",
        StrainRate,
        strain_rate::strain_rate
    );
    step!(
        BONDED_RATES,
        "bonded_rates",
        StrainRate,
        bonded::bonded_rates.after(strain_rate::strain_rate)
    );
    step!(
        GHOST_RATES,
        "ghost_rates",
        StrainRate,
        ghost::ghost_rates
            .after(strain_rate::strain_rate)
            .after(bonded::bonded_rates)
    );
    step!(
        CONSTITUTIVE,
        "constitutive",
        Constitutive,
        constitutive::constitutive
    );
    step!(
        DAMAGE_STATE,
        "damage_state",
        Damage,
        damage_state::damage_state
    );
    step!(
        DAMAGE,
        "damage",
        Damage,
        damage::damage.after(damage_state::damage_state)
    );
    step!(MOMENTUM, "momentum", Momentum, momentum::momentum);
    step!(
        WALL_CONTACT,
        "wall_contact",
        Contact,
        wall_contact::wall_contact
    );
    // Both contact systems add to `Acceleration`: order them.
    step!(
        BODY_CONTACT,
        "body_contact",
        Contact,
        body_contact::body_contact.after(wall_contact::wall_contact)
    );
    step!(
        BONDED_FORCES,
        "bonded_forces",
        Contact,
        bonded::bonded_forces.after(wall_contact::wall_contact)
    );
    // After the penalty (which sets the boundaries' force), before the other contacts.
    step!(
        GHOST_FORCES,
        "ghost_forces",
        Contact,
        ghost::ghost_forces
            .after(wall_contact::wall_contact)
            .before(body_contact::body_contact)
            .before(bonded::bonded_forces)
    );
    step!(REPULSION, "repulsion", Repulsion, repulsion::repulsion);
    step!(INTEGRATE, "integrate", Integrate, integrate::integrate);
    step!(
        WALL_GUARD,
        "wall_guard",
        Integrate,
        wall_guard::wall_guard.after(integrate::integrate)
    );
    step!(
        DIAGNOSTICS,
        "diagnostics",
        Diagnostics,
        diagnostics::diagnostics
    );
}

impl serde::Serialize for SphSet {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&format!("{self:?}"))
    }
}

/// The systems a scene will run, in order.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SchedulePlan {
    /// Systems in pipeline order.
    pub systems: Vec<PlannedSystem>,
}

impl SchedulePlan {
    /// Whether a system of that name is planned.
    pub fn has(&self, name: &str) -> bool {
        self.systems.iter().any(|s| s.name == name)
    }

    /// Human-readable listing for `ecap-ecs schedule`.
    pub fn describe(&self) -> String {
        let mut out = String::new();
        for (k, s) in self.systems.iter().enumerate() {
            let why = match &s.reason {
                None => "core".to_string(),
                Some(r) => format!("on: {r}"),
            };
            out.push_str(&format!(
                "{:>2}. {:<14} {:<16} {}\n",
                k + 1,
                format!("{:?}", s.set),
                s.name,
                why
            ));
        }
        out
    }
}

/// Decides the systems of a scene.
pub fn plan(ls: &LoadedScene) -> SchedulePlan {
    use steps::*;
    let sc = &ls.scene;
    let mut v = vec![TIME_STEP.core()];
    if let Some(p) = &sc.punch {
        v.push(MOVE_BOUNDARIES.on(format!(
            "punch moves at {} m/s (physical {} m/s)",
            p.simulated_speed, p.physical_speed
        )));
    }
    if sc.numerics.reorder_every > 0 {
        v.push(REORDER.on(format!(
            "numerics.reorder_every = {}: the particle table is sorted into cell order every {} steps",
            sc.numerics.reorder_every, sc.numerics.reorder_every
        )));
    }
    v.push(NEIGHBORS.core());
    let has_walls = !sc.boundaries.is_empty() || sc.die.is_some();
    let ghost = sc.numerics.wall_model == crate::scene::WallModel::Ghost && has_walls;
    let mut wall_names: Vec<&str> = sc.boundaries.iter().map(|b| b.name.as_str()).collect();
    if sc.die.is_some() {
        wall_names.push("die");
    }
    if sc.punch.is_some() && sc.die.is_some() {
        wall_names.push("punch");
    }
    if ghost {
        v.push(GHOST_IMAGES.on(format!(
            "numerics.wall_model = Ghost: mirror images of the particles within 2h + skin of {wall_names:?}, listed with the Verlet lists"
        )));
    }
    v.push(DENSITY.core());
    // Without the gradient correction the density system's pair pass also sums the velocity
    // gradient (one pass for both); the corrected gradient needs its own pass after the
    // density update.
    if sc.numerics.gradient_correction {
        v.push(STRAIN_RATE.on(
            "numerics.gradient_correction: the corrected velocity gradient M⁻¹L takes its own pair pass",
        ));
    }
    let bonded =
        sc.bodies.len() > 1 && sc.numerics.body_interface == crate::scene::BodyInterface::Bonded;
    if bonded {
        let names: Vec<&str> = sc.bodies.iter().map(|b| b.name.as_str()).collect();
        v.push(BONDED_RATES.on(format!(
            "numerics.body_interface = Bonded: bodies {names:?} are one continuum (velocity gradient and continuity across them)"
        )));
    }
    if ghost {
        v.push(GHOST_RATES.on(
            "numerics.wall_model = Ghost: the images' terms of the continuity equation and the velocity gradient",
        ));
    }
    v.push(CONSTITUTIVE.core());
    v.push(MOMENTUM.core());
    // Damage and the repulsion of failed particles only where some body's material has a
    // damage law; a declared but unused material does not switch them on.
    let damaged: Vec<&str> = ls
        .materials
        .iter()
        .filter(|(name, spec)| {
            spec.damage.is_some() && sc.bodies.iter().any(|b| &b.material == *name)
        })
        .map(|(name, _)| name.as_str())
        .collect();
    let coupled = sc.numerics.damage_coupling.invalidates();
    if !damaged.is_empty() && sc.numerics.damage_smoothing > 0.0 {
        v.push(DAMAGE_STATE.on(format!(
            "numerics.damage_smoothing = {}: the damage laws read the stress state averaged over the kernel",
            sc.numerics.damage_smoothing
        )));
    }
    if !damaged.is_empty() {
        v.push(DAMAGE.on(
            if sc.numerics.damage_coupling == crate::scene::DamageCoupling::Erosion {
                format!(
                    "damage law in materials {damaged:?}, eroding (numerics.damage_coupling): failure at D_c without softening"
                )
            } else if coupled {
                format!("damage law in materials {damaged:?}")
            } else {
                format!(
                    "damage law in materials {damaged:?}, uncoupled (numerics.damage_coupling): an indicator, no softening, no invalid particles"
                )
            },
        ));
    }
    if !damaged.is_empty() && coupled {
        v.push(REPULSION.on(format!(
            "invalid particles can appear (damage law in materials {damaged:?})"
        )));
    }
    if !sc.boundaries.is_empty() || sc.die.is_some() {
        let mut names: Vec<&str> = sc.boundaries.iter().map(|b| b.name.as_str()).collect();
        if sc.die.is_some() {
            names.push("die");
        }
        if sc.punch.is_some() {
            names.push("punch");
        }
        let safety = if ghost {
            format!(
                " (with the ghost walls: a safety net of range {} dx)",
                sc.numerics
                    .ghost_wall_range_over_dx
                    .unwrap_or(crate::scene::GHOST_WALL_RANGE_OVER_DX)
            )
        } else {
            String::new()
        };
        v.push(WALL_CONTACT.on(if sc.numerics.wall_friction > 0.0 {
            format!(
                "boundaries {names:?}, with Coulomb friction µ = {}",
                sc.numerics.wall_friction
            )
        } else {
            format!("boundaries {names:?}")
        } + &safety));
    }
    if ghost {
        v.push(GHOST_FORCES.on(
            "numerics.wall_model = Ghost: the images' terms of momentum and energy (viscosity, artificial stress), the walls' reaction",
        ));
    }
    if bonded {
        v.push(
            BONDED_FORCES
                .on("numerics.body_interface = Bonded: momentum and energy across the bodies"),
        );
    } else if sc.bodies.len() > 1 {
        let names: Vec<&str> = sc.bodies.iter().map(|b| b.name.as_str()).collect();
        v.push(BODY_CONTACT.on(if sc.numerics.body_friction > 0.0 {
            format!(
                "bodies {names:?} touch through contact only, with Coulomb friction µ = {}",
                sc.numerics.body_friction
            )
        } else {
            format!("bodies {names:?} touch through contact only")
        }));
    }
    v.push(INTEGRATE.core());
    if sc.die.is_some() {
        v.push(WALL_GUARD.on("die walls are impenetrable: particles behind them are put back"));
    }
    v.push(DIAGNOSTICS.core());
    v.sort_by_key(|s| SphSet::ORDER.iter().position(|o| *o == s.set));
    SchedulePlan { systems: v }
}

/// A schedule with the sets chained in [`SphSet::ORDER`] and the single-threaded executor
/// (parallelism lives inside systems; the multi-threaded executor costs more per step than
/// it saves here).
pub fn empty_schedule() -> Schedule {
    use bevy_ecs::schedule::ScheduleConfigs;
    let mut s = Schedule::new(SphStep);
    s.set_executor(SingleThreadedExecutor::new());
    // The same configuration as the tuple `(SphSet::TimeStep, ..., SphSet::Diagnostics).chain()`.
    let sets = ScheduleConfigs::Configs {
        configs: SphSet::ORDER.iter().map(|set| set.into_configs()).collect(),
        collective_conditions: Vec::new(),
        metadata: Default::default(),
    };
    s.configure_sets(sets.chain());
    s
}

/// Wall-clock seconds spent in each planned system (filled only when the schedule was built
/// with profiling, see [`add_planned`]).
#[derive(Resource, Clone, Debug, Default)]
pub struct SystemTimes {
    /// System names, in plan order.
    pub names: Vec<&'static str>,
    /// Accumulated seconds per system.
    pub seconds: Vec<f64>,
    /// The order in which the marks ran in the first step (plan indices): each system's
    /// time is the time since the previous mark, so this must be 0, 1, 2, ….
    pub first_step_order: Vec<usize>,
    last: Option<std::time::Instant>,
}

/// Slot k of a profiled schedule: system k of the plan and its mark, after slot k − 1.
/// **Bug fixed**: without the slots, two systems of one set ordered only among themselves
/// (`integrate` then `wall_guard`, `wall_contact` then `body_contact`) could run before the
/// first one's mark, and the second mark took both systems' time (`--profile` showed
/// `integrate` at 0.0 %).
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct ProfileSlot(usize);

fn profile_start(mut t: ResMut<SystemTimes>) {
    t.last = Some(std::time::Instant::now());
}

fn profile_mark(k: usize) -> impl FnMut(ResMut<SystemTimes>) {
    move |mut t: ResMut<SystemTimes>| {
        let now = std::time::Instant::now();
        if let Some(last) = t.last {
            t.seconds[k] += (now - last).as_secs_f64();
        }
        t.last = Some(now);
        if t.first_step_order.len() < t.names.len() {
            t.first_step_order.push(k);
        }
    }
}

fn add_one<M>(
    s: &mut Schedule,
    sys: impl IntoScheduleConfigs<ScheduleSystem, M>,
    set: SphSet,
    profile: Option<usize>,
) {
    match profile {
        None => s.add_systems(sys.in_set(set)),
        Some(0) => s.add_systems(
            (profile_start, sys, profile_mark(0))
                .chain()
                .in_set(set)
                .in_set(ProfileSlot(0)),
        ),
        Some(k) => s
            .configure_sets(ProfileSlot(k).after(ProfileSlot(k - 1)))
            .add_systems(
                (sys, profile_mark(k))
                    .chain()
                    .in_set(set)
                    .in_set(ProfileSlot(k)),
            ),
    };
}

/// Adds the planned systems to a schedule. With `profile`, each system is followed by a
/// timing mark and a [`SystemTimes`] resource is inserted into `world`.
pub fn add_planned(s: &mut Schedule, plan: &SchedulePlan, world: &mut World, profile: bool) {
    if profile {
        world.insert_resource(SystemTimes {
            names: plan.systems.iter().map(|p| p.name).collect(),
            seconds: vec![0.0; plan.systems.len()],
            first_step_order: Vec::new(),
            last: None,
        });
    }
    for (k, p) in plan.systems.iter().enumerate() {
        (p.add)(s, p.set, profile.then_some(k));
    }
}
