//! Builds the world of a scene: resources, particles on lattices, boundary particles.

use crate::components::*;
use crate::kernel::CubicSpline;
use crate::resources::*;
use crate::scene::{InitialVelocity, LoadedScene};
use crate::systems::ghost::{WallSeg, join_smooth, taper_reentrant};
use bevy_ecs::prelude::*;
use glam::DVec2;

pub use crate::scene::lattice;

/// Boundary particles along a segment a→b at spacing ≤ dx (material on the left), with
/// `layers` layers going right. Returns (position, normal).
pub fn segment_particles(a: DVec2, b: DVec2, dx: f64, layers: u32) -> Vec<(DVec2, DVec2)> {
    let t = b - a;
    let len = t.length();
    let n_seg = (len / dx - 1e-9).ceil().max(1.0) as usize;
    let s = len / n_seg as f64;
    let dir = t / len;
    let normal = DVec2::new(-dir.y, dir.x);
    let mut out = Vec::new();
    for layer in 0..layers {
        for k in 0..n_seg {
            let p = a + dir * ((k as f64 + 0.5) * s) - normal * (layer as f64 * dx);
            out.push((p, normal));
        }
    }
    out
}

/// Flags boundary particles at sharp corners: a particle whose normal differs by more than
/// 20° from the normals of both of its two nearest neighbours on the same boundary.
pub fn mark_corners(ps: &mut [BoundaryParticle], dx: f64) {
    let cos20 = 20f64.to_radians().cos();
    let flags: Vec<bool> = (0..ps.len())
        .map(|i| {
            let mut near: Vec<(f64, usize)> = (0..ps.len())
                .filter(|&j| j != i && ps[j].boundary == ps[i].boundary)
                .map(|j| ((ps[j].x - ps[i].x).length(), j))
                .filter(|(d, _)| *d < 1.1 * dx)
                .collect();
            near.sort_by(|a, b| a.0.total_cmp(&b.0));
            near.len() >= 2
                && near[..2]
                    .iter()
                    .all(|(_, j)| ps[*j].normal.dot(ps[i].normal) < cos20)
        })
        .collect();
    for (p, f) in ps.iter_mut().zip(flags) {
        p.corner = f;
    }
}

/// The particle nearest each tracked point at set-up, by id (= its row at set-up and in
/// [`crate::run::Simulation::state`]).
#[derive(Resource, Clone, Debug, Default)]
pub struct Tracked(pub Vec<(String, usize)>);

/// The die geometry of an ECAP scene.
#[derive(Resource, Clone, Debug)]
pub struct Die(pub crate::die::DieGeometry);

/// Builds the world for a validated scene: the bodies' particles, the boundary particles
/// (plain boundaries, the die, the punch), then the resources.
pub fn build_world(ls: &LoadedScene, time_scale: f64) -> World {
    let dx = ls.scene.numerics.dx;
    let mut world = World::new();
    let table = material_table(ls);
    let (bodies, body_x) = spawn_bodies(&mut world, ls, &table);
    let mut walls = Walls {
        ghost_reach: 2.0 * ls.scene.numerics.h_over_dx * dx + ls.scene.numerics.skin_over_dx * dx,
        ghost_taper: ls.scene.numerics.ghost_corner_taper_over_dx * dx,
        ..Walls::default()
    };
    walls.add_boundaries(ls, dx);
    let die = walls.add_die(ls, dx);
    if let (Some(p), Some(g)) = (&ls.scene.punch, &die) {
        walls.add_punch(p, g, &body_x, ls.scene.numerics.wall_range_over_dx, dx);
    }
    mark_corners(&mut walls.particles, dx);
    let wall_x: Vec<DVec2> = walls.particles.iter().map(|p| p.x).collect();
    world.spawn_batch(walls.particles);
    insert_resources(
        &mut world,
        ls,
        time_scale,
        Layout {
            table,
            bodies,
            boundaries: walls.info,
            body_x,
            wall_x,
            die,
            ghost: walls.ghost,
        },
    );
    world
}

/// The scene's materials in a table, in name order (a body's `Material::id` is its index).
fn material_table(ls: &LoadedScene) -> MaterialTable {
    let mut table = MaterialTable::default();
    for (name, spec) in &ls.materials {
        table.entries.push((name.clone(), spec.clone()));
    }
    table
}

/// Spawns every body's particles on its lattice, in body order (a particle's id is its spawn
/// index); returns the bodies and the particles' positions in id order.
fn spawn_bodies(
    world: &mut World,
    ls: &LoadedScene,
    table: &MaterialTable,
) -> (Bodies, Vec<DVec2>) {
    let dx = ls.scene.numerics.dx;
    let mut bodies = Bodies::default();
    let mut xs = Vec::new();
    let mut batch = Vec::new();
    for (bi, b) in ls.scene.bodies.iter().enumerate() {
        let mid = table
            .entries
            .iter()
            .position(|(name, _)| *name == b.material)
            .expect("material validated when the scene was loaded") as u16;
        let spec = &table.entries[mid as usize].1;
        let pts = lattice(&b.shape, dx);
        let material = Material::from_spec(mid, spec);
        let mass = spec.density * dx * dx;
        for p in &pts {
            let fixed = b.fixed.iter().any(|r| r.contains(p.x, p.y));
            let v = if fixed {
                DVec2::ZERO
            } else {
                initial_velocity(&b.velocity, *p, material.c0)
            };
            let particle = Particle {
                body: bi as u16,
                mass,
                fixed,
                id: xs.len() as u32,
            };
            batch.push(ParticleBundle::new(particle, material, *p, v));
            xs.push(*p);
        }
        bodies.0.push(BodyInfo {
            name: b.name.clone(),
            material: mid,
            particles: pts.len(),
        });
    }
    world.spawn_batch(batch);
    (bodies, xs)
}

/// The boundaries (plain, die, punch) and their particles, in boundary order.
#[derive(Default)]
struct Walls {
    info: Boundaries,
    particles: Vec<BoundaryParticle>,
    /// The wall surfaces as the ghost walls read them ([`crate::systems::ghost`]).
    ghost: Vec<crate::systems::ghost::WallSeg>,
    /// 2h + skin: how far past a smooth joint a ghost image's source may project.
    ghost_reach: f64,
    /// Fade-in length of the image pairs at a re-entrant die corner, m (0: none).
    ghost_taper: f64,
}

impl Walls {
    /// A new boundary; returns its index.
    fn open(&mut self, name: &str, motion: Option<Motion>) -> u16 {
        let k = self.info.0.len() as u16;
        self.info.0.push(BoundaryInfo {
            name: name.into(),
            velocity: DVec2::ZERO,
            displacement: DVec2::ZERO,
            force: DVec2::ZERO,
            motion,
        });
        k
    }

    /// A particle of boundary `k`, at rest.
    fn push(&mut self, k: u16, x: DVec2, normal: DVec2) {
        self.particles.push(BoundaryParticle {
            x,
            x0: x,
            v: DVec2::ZERO,
            normal,
            boundary: k,
            corner: false,
        });
    }

    /// The scene's plain boundaries: particles along their segments.
    fn add_boundaries(&mut self, ls: &LoadedScene, dx: f64) {
        for bd in &ls.scene.boundaries {
            let k = self.open(&bd.name, None);
            let mut chain: Vec<WallSeg> = bd
                .segments
                .iter()
                .map(|(a, b)| {
                    let (a, b) = (DVec2::new(a.0, a.1), DVec2::new(b.0, b.1));
                    let d = (b - a).normalize();
                    WallSeg::new(a, b, DVec2::new(-d.y, d.x), k)
                })
                .collect();
            join_smooth(&mut chain, self.ghost_reach);
            self.ghost.extend(chain);
            for (a, b) in &bd.segments {
                for (p, n) in
                    segment_particles(DVec2::new(a.0, a.1), DVec2::new(b.0, b.1), dx, bd.layers)
                {
                    self.push(k, p, n);
                }
            }
        }
    }

    /// The die: fixed wall particles from its parameters.
    fn add_die(&mut self, ls: &LoadedScene, dx: f64) -> Option<crate::die::DieGeometry> {
        let g = crate::die::build_die(ls.scene.die.as_ref()?, dx)
            .expect("die validated when the scene was loaded");
        let k = self.open("die", None);
        for w in &g.particles {
            self.push(k, w.position, w.normal);
        }
        // The wall surfaces: the inner wall has the material on its right, the outer wall on
        // its left (src/die/mod.rs).
        for (wi, line) in g.walls.iter().enumerate() {
            let side = if wi == crate::die::INNER_WALL {
                -1.0
            } else {
                1.0
            };
            let mut chain: Vec<WallSeg> = line
                .windows(2)
                .filter(|p| p[0].distance(p[1]) > 1e-12)
                .map(|p| {
                    let d = (p[1] - p[0]).normalize();
                    WallSeg::new(p[0], p[1], side * DVec2::new(-d.y, d.x), k)
                })
                .collect();
            join_smooth(&mut chain, self.ghost_reach);
            if self.ghost_taper > 0.0 {
                taper_reentrant(&mut chain, self.ghost_taper);
            }
            self.ghost.extend(chain);
        }
        Some(g)
    }

    /// The punch: a row across the entry channel at the penalty range above the highest body
    /// particle in it (touching, no force).
    fn add_punch(
        &mut self,
        p: &crate::scene::PunchSpec,
        g: &crate::die::DieGeometry,
        body_x: &[DVec2],
        wall_range_over_dx: f64,
        dx: f64,
    ) {
        let y = g.punch_start_y(body_x, wall_range_over_dx * dx);
        let k = self.open(
            "punch",
            Some(Motion {
                dir: g.entry_dir,
                program: p.clone(),
            }),
        );
        // Material below: walk from the inner wall (x = 0) to the outer wall (x = −W), a
        // quarter spacing clear of each wall.
        let (lo, hi) = g.entry_rect();
        // The punch face for the ghost walls: the line of its first row, across the channel.
        self.ghost.push(WallSeg::new(
            DVec2::new(hi.x, y),
            DVec2::new(lo.x, y),
            DVec2::new(0.0, -1.0),
            k,
        ));
        let a = DVec2::new(hi.x - 0.25 * dx, y);
        let b = DVec2::new(lo.x + 0.25 * dx, y);
        for (pos, n) in segment_particles(a, b, dx, p.layers) {
            self.push(k, pos, n);
        }
    }
}

/// What the particles of a scene leave for its resources.
struct Layout {
    table: MaterialTable,
    bodies: Bodies,
    boundaries: Boundaries,
    body_x: Vec<DVec2>,
    wall_x: Vec<DVec2>,
    die: Option<crate::die::DieGeometry>,
    ghost: Vec<WallSeg>,
}

/// The domain, the tracked points, the configuration and every resource the systems read.
fn insert_resources(world: &mut World, ls: &LoadedScene, time_scale: f64, l: Layout) {
    let nm = &ls.scene.numerics;
    let dx = nm.dx;
    let kernel = CubicSpline::new(nm.h_over_dx * dx);
    // Domain: the initial layout's bounding box grown by half its size on each side.
    let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
    for p in l.body_x.iter().chain(&l.wall_x) {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let margin = (hi - lo).max_element() * 0.5 + 4.0 * kernel.h;
    world.insert_resource(Domain {
        min: lo - DVec2::splat(margin),
        max: hi + DVec2::splat(margin),
    });
    world.insert_resource(tracked(ls, &l.body_x));
    world.insert_resource(sim_config(ls, kernel, time_scale));
    let columns = crate::systems::reorder::ParticleColumns::core(world);
    world.insert_resource(columns);
    world.insert_resource(SimClock::default());
    world.insert_resource(l.table);
    world.insert_resource(l.bodies);
    world.insert_resource(l.boundaries);
    world.insert_resource(NeighborList::default());
    world.insert_resource(BoundarySnapshot::default());
    world.insert_resource(SimError::default());
    world.init_resource::<crate::resources::FrictionHeat>();
    world.init_resource::<crate::resources::ArtificialStressWork>();
    world.init_resource::<crate::resources::ContactWork>();
    world.init_resource::<crate::systems::momentum::MomentumRecords>();
    world.init_resource::<crate::systems::damage::DamageLog>();
    world.init_resource::<crate::systems::damage_state::DamageState>();
    if nm.wall_model == crate::scene::WallModel::Ghost {
        world.insert_resource(crate::systems::ghost::GhostWalls::new(
            l.ghost,
            nm.ghost_unilateral,
        ));
    }
    if let Some(g) = l.die {
        world.insert_resource(Die(g));
        world.insert_resource(crate::systems::wall_guard::WallGuard::default());
    }
}

/// The body particle nearest each tracked point.
fn tracked(ls: &LoadedScene, body_x: &[DVec2]) -> Tracked {
    let mut tracked = Tracked::default();
    for t in &ls.scene.tracked {
        let at = DVec2::new(t.at.0, t.at.1);
        let (row, _) = body_x
            .iter()
            .enumerate()
            .map(|(i, p)| (i, (*p - at).length_squared()))
            .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
        tracked.0.push((t.name.clone(), row));
    }
    tracked
}

/// The numerics as the systems read them.
fn sim_config(ls: &LoadedScene, kernel: CubicSpline, time_scale: f64) -> SimConfig {
    let nm = &ls.scene.numerics;
    let dx = nm.dx;
    SimConfig {
        dx,
        kernel,
        cfl: nm.cfl,
        alpha: nm.alpha,
        beta: nm.beta,
        art_eps: nm.art_stress_eps,
        art_n: nm.art_stress_n,
        w_dx: kernel.w(dx),
        skin: nm.skin_over_dx * dx,
        wall_penalty: nm.wall_penalty,
        wall_range: match nm.wall_model {
            crate::scene::WallModel::Ghost => nm
                .ghost_wall_range_over_dx
                .unwrap_or(crate::scene::GHOST_WALL_RANGE_OVER_DX),
            crate::scene::WallModel::Penalty => nm.wall_range_over_dx,
        } * dx,
        wall_friction: nm.wall_friction,
        body_friction: nm.body_friction,
        time_scale,
        dt_collapse_fraction: nm.dt_collapse_fraction,
        gradient_correction: nm.gradient_correction,
        density_diffusion: nm.density_diffusion,
        damage_smoothing: nm.damage_smoothing * kernel.h,
        damage_time_window: nm.damage_time_window,
        damage_coupled: nm.damage_coupling.invalidates(),
        damage_softens: nm.damage_coupling.softens(),
        debris: crate::schedule::plan(ls).has("repulsion"),
        debris_damping: nm.debris_damping,
        reorder_every: nm.reorder_every,
        simd: nm.simd && cfg!(target_arch = "x86_64"),
        avx2: nm.simd && nm.avx2 && has_avx2(),
        avx512: nm.simd && nm.avx2 && nm.avx512 && has_avx2() && has_avx512(),
    }
}

/// Initial velocity of a particle at `p`.
pub fn initial_velocity(v: &InitialVelocity, p: DVec2, c0: f64) -> DVec2 {
    match v {
        InitialVelocity::Rest => DVec2::ZERO,
        InitialVelocity::Uniform { vx, vy } => DVec2::new(*vx, *vy),
        InitialVelocity::CantileverMode1 {
            v_f,
            length,
            kl,
            x0,
        } => {
            let s = p.x - x0;
            if s < 0.0 {
                return DVec2::ZERO;
            }
            let kl = *kl;
            let k = kl / length;
            let m = kl.sin() + kl.sinh();
            let n = kl.cos() + kl.cosh();
            let q = 2.0 * (kl.cos() * kl.sinh() - kl.sin() * kl.cosh());
            let ks = k * s;
            let vy = v_f * c0 * (m * (ks.cos() - ks.cosh()) - n * (ks.sin() - ks.sinh())) / q;
            DVec2::new(0.0, vy)
        }
    }
}

/// Whether this processor has AVX-512F and AVX-512VL (for the four-lane pair loops compiled
/// with 32 vector registers, `numerics.avx512`).
fn has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether this processor has AVX2 (for the four-lane pair loops, `numerics.avx2`).
fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Rect, Shape};

    #[test]
    fn paper_can_layout_counts() {
        // docs/physics.md §1: 8 × 49 mm core → 6,272 particles; 10 × 50 mm can minus the hole → 1,728.
        let dx = 0.25e-3;
        let core = Shape::Rectangle(Rect {
            min: (-9e-3, 0.5e-3),
            max: (-1e-3, 49.5e-3),
        });
        let can = Shape::RectangleWithHole {
            outer: Rect {
                min: (-10e-3, 0.0),
                max: (0.0, 50e-3),
            },
            hole: Rect {
                min: (-9e-3, 0.5e-3),
                max: (-1e-3, 49.5e-3),
            },
        };
        assert_eq!(lattice(&core, dx).len(), 6272);
        assert_eq!(lattice(&can, dx).len(), 1728);
    }

    #[test]
    fn segment_spacing_and_normal() {
        let pts = segment_particles(DVec2::new(0.0, 1.0), DVec2::new(0.0, 0.0), 0.1, 2);
        assert_eq!(pts.len(), 20);
        // Walking down with material on the left: material is at +x.
        assert!((pts[0].1 - DVec2::X).length() < 1e-12);
        assert!(pts[10].0.x < 0.0);
    }

    #[test]
    fn cantilever_mode_tip_velocity() {
        // At the free end the mode shape is normalised so that |v_y| ≈ V_f c₀ (GMS 2001).
        let v = initial_velocity(
            &InitialVelocity::CantileverMode1 {
                v_f: 0.01,
                length: 0.2,
                kl: 1.875104,
                x0: 0.0,
            },
            DVec2::new(0.2, 0.0),
            57.03,
        );
        assert!((v.y.abs() - 0.5703).abs() / 0.5703 < 0.01, "{v}");
    }
}
