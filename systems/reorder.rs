//! Cell-ordered storage: every `numerics.reorder_every` steps the rows of the particle table
//! are permuted into the Z (Morton) order of the neighbour-search cells, so that particles
//! close in space are close in memory, and the lists are rebuilt.
//!
//! The particles are set up body by body, row by row of the lattice. As the material flows
//! through the die, a particle's neighbours come from rows further and further away in the
//! table, so the pair passes gather from a wider window of memory and the blocks of
//! [`crate::systems::neighbors::pair_pass`] span more rows. Sorting by cells puts each
//! neighbourhood back into a few hundred consecutive rows. Z order keeps both directions
//! local, which matters here: the billet runs along y in the entry channel and along x in the
//! exit channel.
//!
//! A particle's identity is its [`Particle::id`], which moves with its row; outputs are
//! written in id order ([`crate::run::Simulation::state`]), so frames and series do not
//! depend on whether or how often the table was sorted. The sums of a pass are taken in list
//! order, which the permutation changes, so a run with another period agrees with this one to
//! round-off, not to the bit. A run is still the same on any number of threads.
//!
//! Every component of the particle table is permuted, which needs its type: the core
//! components are registered in [`ParticleColumns`] at set-up, and a system added from
//! outside the crate that puts its own component on the particles registers it with
//! [`crate::run::SimulationBuilder::particle_component`]. A particle table holding a
//! component that is not registered stops the run at the first reorder with a message
//! naming it, rather than leaving that column in the old order.

use crate::components::{
    Acceleration, Damage, Density, Energy, Kinematics, Material, Particle, StrainRate, Stress,
};
use crate::resources::{BlowUp, NeighborList, SimClock, SimConfig, SimError};
use bevy_ecs::component::{ComponentId, Mutable};
use bevy_ecs::prelude::*;
use glam::DVec2;

/// Moves the rows of one component column: row k takes the value of old row `perm[k]`.
pub type PermuteFn = fn(&mut World, &[u32]);

/// The component types of the particle table that [`reorder`] can permute.
#[derive(Resource, Default, Clone)]
pub struct ParticleColumns {
    /// Component id, type name and permutation of each registered column.
    pub columns: Vec<(ComponentId, &'static str, PermuteFn)>,
}

impl ParticleColumns {
    /// The core particle components.
    pub fn core(world: &mut World) -> Self {
        let mut c = Self::default();
        c.register::<Particle>(world);
        c.register::<Material>(world);
        c.register::<Kinematics>(world);
        c.register::<Acceleration>(world);
        c.register::<Density>(world);
        c.register::<StrainRate>(world);
        c.register::<Stress>(world);
        c.register::<Damage>(world);
        c.register::<Energy>(world);
        c
    }

    /// Registers a particle component type (idempotent).
    pub fn register<T: Component<Mutability = Mutable> + Clone>(&mut self, world: &mut World) {
        let id = world.register_component::<T>();
        if !self.columns.iter().any(|(c, _, _)| *c == id) {
            self.columns
                .push((id, std::any::type_name::<T>(), permute_column::<T>));
        }
    }
}

fn permute_column<T: Component<Mutability = Mutable> + Clone>(world: &mut World, perm: &[u32]) {
    let mut qs = world.query_filtered::<&mut T, With<Particle>>();
    let mut q = qs.query_mut(world);
    let Some(mut col) = crate::particle_table!(q) else {
        return;
    };
    let s = col.bypass_change_detection();
    let old: Vec<T> = s.to_vec();
    for (dst, &src) in s.iter_mut().zip(perm) {
        *dst = old[src as usize].clone();
    }
}

/// Spreads the low 32 bits of `v` to the even bits of a u64.
fn spread(v: u64) -> u64 {
    let mut x = v & 0xFFFF_FFFF;
    x = (x | (x << 16)) & 0x0000_FFFF_0000_FFFF;
    x = (x | (x << 8)) & 0x00FF_00FF_00FF_00FF;
    x = (x | (x << 4)) & 0x0F0F_0F0F_0F0F_0F0F;
    x = (x | (x << 2)) & 0x3333_3333_3333_3333;
    x = (x | (x << 1)) & 0x5555_5555_5555_5555;
    x
}

/// The new row order: old rows sorted by the Z order of their cell (side `cell`), ties by
/// old row. Non-finite positions sort last.
pub fn cell_order(x: &[DVec2], cell: f64) -> Vec<u32> {
    let mut lo = DVec2::splat(f64::INFINITY);
    for p in x.iter().filter(|p| p.is_finite()) {
        lo = lo.min(*p);
    }
    let inv = 1.0 / cell;
    let mut keyed: Vec<(u64, u32)> = x
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let key = if p.is_finite() {
                let c = ((*p - lo) * inv).min(DVec2::splat(u32::MAX as f64));
                spread(c.x as u64) | (spread(c.y as u64) << 1)
            } else {
                u64::MAX
            };
            (key, i as u32)
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// Sorts the particle table into cell order every `numerics.reorder_every` steps (never at
/// step 0, where the table is in lattice order).
pub fn reorder(world: &mut World) {
    let every = world.resource::<SimConfig>().reorder_every;
    let step = world.resource::<SimClock>().step;
    if every == 0 || step == 0 || !step.is_multiple_of(every) {
        return;
    }
    if let Err(e) = reorder_now(world)
        && world.resource::<SimError>().0.is_none()
    {
        let clock = world.resource::<SimClock>();
        let (step, time) = (clock.step, clock.t);
        world.resource_mut::<SimError>().0 = Some(BlowUp {
            step,
            time,
            particle: None,
            body: String::new(),
            quantity: "reorder".into(),
            value: every as f64,
            message: e,
        });
    }
}

/// Sorts the particle table into cell order now and marks the lists for a rebuild.
pub fn reorder_now(world: &mut World) -> Result<(), String> {
    let cols = world
        .get_resource::<ParticleColumns>()
        .cloned()
        .unwrap_or_default();
    let first = world
        .query_filtered::<Entity, With<Particle>>()
        .iter(world)
        .next();
    let Some(first) = first else {
        return Ok(());
    };
    for &c in world.entity(first).archetype().components() {
        if !cols.columns.iter().any(|(id, _, _)| *id == c) {
            let name = world
                .components()
                .get_info(c)
                .map_or_else(|| format!("{c:?}"), |i| i.name().to_string());
            return Err(format!(
                "the particles carry the component `{name}`, which is not registered for \
                 reordering (numerics.reorder_every): register it with \
                 SimulationBuilder::particle_component::<{name}>(), or set \
                 numerics.reorder_every = 0"
            ));
        }
    }
    let x: Vec<DVec2> = world
        .query_filtered::<&Kinematics, With<Particle>>()
        .iter(world)
        .map(|k| k.x)
        .collect();
    let cfg = world.resource::<SimConfig>();
    let perm = cell_order(&x, cfg.list_radius());
    if perm.iter().enumerate().all(|(k, &i)| k == i as usize) {
        return Ok(());
    }
    for (_, _, f) in &cols.columns {
        f(world, &perm);
    }
    let mut nl = world.resource_mut::<NeighborList>();
    nl.dirty = true;
    nl.active_fresh = false;
    nl.reorders += 1;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn z_order_keeps_a_2x2_block_together() {
        // Cells (0,0) (1,0) (0,1) (1,1) come before (2,0).
        let x: Vec<DVec2> = [(2.5, 0.5), (1.5, 1.5), (0.5, 0.5), (0.5, 1.5), (1.5, 0.5)]
            .iter()
            .map(|&(a, b)| DVec2::new(a, b))
            .collect();
        let order = cell_order(&x, 1.0);
        assert_eq!(order, vec![2, 4, 3, 1, 0]);
    }

    #[test]
    fn spread_interleaves_bits() {
        assert_eq!(spread(0b1011), 0b1000101);
        assert_eq!(spread(u32::MAX as u64), 0x5555_5555_5555_5555);
    }
}
