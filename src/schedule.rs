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

/// The pipeline of one step, in order.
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
    /// All sets in pipeline order.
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
    let sc = &ls.scene;
    let mut v = Vec::new();
    let core = |name, set| PlannedSystem {
        name,
        set,
        reason: None,
    };
    v.push(core("time_step", SphSet::TimeStep));
    if let Some(p) = &sc.punch {
        v.push(PlannedSystem {
            name: "move_boundaries",
            set: SphSet::Boundaries,
            reason: Some(format!(
                "punch moves at {} m/s (physical {} m/s)",
                p.simulated_speed, p.physical_speed
            )),
        });
    }
    if sc.numerics.reorder_every > 0 {
        v.push(PlannedSystem {
            name: "reorder",
            set: SphSet::Neighbors,
            reason: Some(format!(
                "numerics.reorder_every = {}: the particle table is sorted into cell order every {} steps",
                sc.numerics.reorder_every, sc.numerics.reorder_every
            )),
        });
    }
    v.push(core("neighbors", SphSet::Neighbors));
    v.push(core("density", SphSet::Density));
    // Without the gradient correction the density system's pair pass also sums the velocity
    // gradient (one pass for both); the corrected gradient needs its own pass after the
    // density update.
    if sc.numerics.gradient_correction {
        v.push(PlannedSystem {
            name: "strain_rate",
            set: SphSet::StrainRate,
            reason: Some(
                "numerics.gradient_correction: the corrected velocity gradient M⁻¹L takes its own pair pass".into(),
            ),
        });
    }
    let bonded =
        sc.bodies.len() > 1 && sc.numerics.body_interface == crate::scene::BodyInterface::Bonded;
    if bonded {
        let names: Vec<&str> = sc.bodies.iter().map(|b| b.name.as_str()).collect();
        v.push(PlannedSystem {
            name: "bonded_rates",
            set: SphSet::StrainRate,
            reason: Some(format!(
                "numerics.body_interface = Bonded: bodies {names:?} are one continuum (velocity gradient and continuity across them)"
            )),
        });
    }
    v.push(core("constitutive", SphSet::Constitutive));
    v.push(core("momentum", SphSet::Momentum));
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
        v.push(PlannedSystem {
            name: "damage_state",
            set: SphSet::Damage,
            reason: Some(format!(
                "numerics.damage_smoothing = {}: the damage laws read the stress state averaged over the kernel",
                sc.numerics.damage_smoothing
            )),
        });
    }
    if !damaged.is_empty() {
        v.push(PlannedSystem {
            name: "damage",
            set: SphSet::Damage,
            reason: Some(if sc.numerics.damage_coupling == crate::scene::DamageCoupling::Erosion {
                format!(
                    "damage law in materials {damaged:?}, eroding (numerics.damage_coupling): failure at D_c without softening"
                )
            } else if coupled {
                format!("damage law in materials {damaged:?}")
            } else {
                format!(
                    "damage law in materials {damaged:?}, uncoupled (numerics.damage_coupling): an indicator, no softening, no invalid particles"
                )
            }),
        });
    }
    if !damaged.is_empty() && coupled {
        v.push(PlannedSystem {
            name: "repulsion",
            set: SphSet::Repulsion,
            reason: Some(format!(
                "invalid particles can appear (damage law in materials {damaged:?})"
            )),
        });
    }
    if !sc.boundaries.is_empty() || sc.die.is_some() {
        let mut names: Vec<&str> = sc.boundaries.iter().map(|b| b.name.as_str()).collect();
        if sc.die.is_some() {
            names.push("die");
        }
        if sc.punch.is_some() {
            names.push("punch");
        }
        v.push(PlannedSystem {
            name: "wall_contact",
            set: SphSet::Contact,
            reason: Some(if sc.numerics.wall_friction > 0.0 {
                format!(
                    "boundaries {names:?}, with Coulomb friction µ = {}",
                    sc.numerics.wall_friction
                )
            } else {
                format!("boundaries {names:?}")
            }),
        });
    }
    if bonded {
        v.push(PlannedSystem {
            name: "bonded_forces",
            set: SphSet::Contact,
            reason: Some(
                "numerics.body_interface = Bonded: momentum and energy across the bodies".into(),
            ),
        });
    } else if sc.bodies.len() > 1 {
        let names: Vec<&str> = sc.bodies.iter().map(|b| b.name.as_str()).collect();
        v.push(PlannedSystem {
            name: "body_contact",
            set: SphSet::Contact,
            reason: Some(if sc.numerics.body_friction > 0.0 {
                format!(
                    "bodies {names:?} touch through contact only, with Coulomb friction µ = {}",
                    sc.numerics.body_friction
                )
            } else {
                format!("bodies {names:?} touch through contact only")
            }),
        });
    }
    v.push(core("integrate", SphSet::Integrate));
    if sc.die.is_some() {
        v.push(PlannedSystem {
            name: "wall_guard",
            set: SphSet::Integrate,
            reason: Some("die walls are impenetrable: particles behind them are put back".into()),
        });
    }
    v.push(core("diagnostics", SphSet::Diagnostics));
    v.sort_by_key(|s| SphSet::ORDER.iter().position(|o| *o == s.set));
    SchedulePlan { systems: v }
}

/// A schedule with the sets chained and the single-threaded executor (parallelism lives
/// inside systems; the multi-threaded executor costs more per step than it saves here).
pub fn empty_schedule() -> Schedule {
    let mut s = Schedule::new(SphStep);
    s.set_executor(SingleThreadedExecutor::new());
    s.configure_sets(
        (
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
        )
            .chain(),
    );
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
    use crate::systems::*;
    if profile {
        world.insert_resource(SystemTimes {
            names: plan.systems.iter().map(|p| p.name).collect(),
            seconds: vec![0.0; plan.systems.len()],
            first_step_order: Vec::new(),
            last: None,
        });
    }
    for (k, p) in plan.systems.iter().enumerate() {
        let pr = profile.then_some(k);
        let set = p.set;
        match p.name {
            "time_step" => add_one(s, time_step::time_step, set, pr),
            "move_boundaries" => add_one(s, boundaries::move_boundaries, set, pr),
            "reorder" => add_one(s, reorder::reorder.before(neighbors::neighbors), set, pr),
            "neighbors" => add_one(s, neighbors::neighbors, set, pr),
            "density" => add_one(s, density::density, set, pr),
            "strain_rate" => add_one(s, strain_rate::strain_rate, set, pr),
            "constitutive" => add_one(s, constitutive::constitutive, set, pr),
            "damage_state" => add_one(s, damage_state::damage_state, set, pr),
            "damage" => add_one(s, damage::damage.after(damage_state::damage_state), set, pr),
            "momentum" => add_one(s, momentum::momentum, set, pr),
            "wall_contact" => add_one(s, wall_contact::wall_contact, set, pr),
            // Both contact systems add to `Acceleration`: order them.
            "body_contact" => add_one(
                s,
                body_contact::body_contact.after(wall_contact::wall_contact),
                set,
                pr,
            ),
            "repulsion" => add_one(s, repulsion::repulsion, set, pr),
            "bonded_rates" => add_one(
                s,
                bonded::bonded_rates.after(strain_rate::strain_rate),
                set,
                pr,
            ),
            "bonded_forces" => add_one(
                s,
                bonded::bonded_forces.after(wall_contact::wall_contact),
                set,
                pr,
            ),
            "integrate" => add_one(s, integrate::integrate, set, pr),
            "wall_guard" => add_one(
                s,
                wall_guard::wall_guard.after(integrate::integrate),
                set,
                pr,
            ),
            "diagnostics" => add_one(s, diagnostics::diagnostics, set, pr),
            other => panic!("plan names unknown system `{other}`"),
        }
    }
}
