//! Builds the world of a scene: resources, particles on lattices, boundary particles.

use crate::components::*;
use crate::kernel::CubicSpline;
use crate::resources::*;
use crate::scene::{InitialVelocity, LoadedScene, Shape};
use bevy_ecs::prelude::*;
use glam::DVec2;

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

/// Builds the world for a validated scene.
pub fn build_world(ls: &LoadedScene, time_scale: f64) -> World {
    let sc = &ls.scene;
    let nm = &sc.numerics;
    let dx = nm.dx;
    let h = nm.h_over_dx * dx;
    let kernel = CubicSpline::new(h);
    let mut world = World::new();

    let mut table = MaterialTable::default();
    let mut mat_index = std::collections::BTreeMap::new();
    for (name, spec) in &ls.materials {
        mat_index.insert(name.clone(), table.entries.len() as u16);
        table.entries.push((name.clone(), spec.clone()));
    }

    let mut bodies = Bodies::default();
    let mut all_x = Vec::new();
    let mut id = 0u32;
    let mut batch = Vec::new();
    for (bi, b) in sc.bodies.iter().enumerate() {
        let mid = mat_index[&b.material];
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
                id,
            };
            batch.push(ParticleBundle::new(particle, material, *p, v));
            id += 1;
            all_x.push(*p);
        }
        bodies.0.push(BodyInfo {
            name: b.name.clone(),
            material: mid,
            particles: pts.len(),
        });
    }
    world.spawn_batch(batch);

    let mut boundaries = Boundaries::default();
    let mut bparts = Vec::new();
    for (k, bd) in sc.boundaries.iter().enumerate() {
        boundaries.0.push(BoundaryInfo {
            name: bd.name.clone(),
            velocity: DVec2::ZERO,
            displacement: DVec2::ZERO,
            force: DVec2::ZERO,
            motion: None,
        });
        for (a, b) in &bd.segments {
            for (p, n) in
                segment_particles(DVec2::new(a.0, a.1), DVec2::new(b.0, b.1), dx, bd.layers)
            {
                bparts.push(BoundaryParticle {
                    x: p,
                    x0: p,
                    v: DVec2::ZERO,
                    normal: n,
                    boundary: k as u16,
                    corner: false,
                });
                all_x.push(p);
            }
        }
    }
    // The die: fixed wall particles from its parameters.
    let die = sc
        .die
        .as_ref()
        .map(|d| crate::die::build_die(d, dx).expect("die validated when the scene was loaded"));
    if let Some(g) = &die {
        let k = boundaries.0.len() as u16;
        boundaries.0.push(BoundaryInfo {
            name: "die".into(),
            velocity: DVec2::ZERO,
            displacement: DVec2::ZERO,
            force: DVec2::ZERO,
            motion: None,
        });
        for w in &g.particles {
            bparts.push(BoundaryParticle {
                x: w.position,
                x0: w.position,
                v: DVec2::ZERO,
                normal: w.normal,
                boundary: k,
                corner: false,
            });
            all_x.push(w.position);
        }
    }
    // The punch: a row across the entry channel at the penalty range above the highest body
    // particle in it (touching, no force).
    if let (Some(p), Some(g)) = (&sc.punch, &die) {
        let (lo, hi) = g.entry_rect();
        let top = all_x[..id as usize]
            .iter()
            .filter(|x| x.x >= lo.x && x.x <= hi.x)
            .map(|x| x.y)
            .fold(f64::NEG_INFINITY, f64::max);
        let y = top + nm.wall_range_over_dx * dx;
        let k = boundaries.0.len() as u16;
        boundaries.0.push(BoundaryInfo {
            name: "punch".into(),
            velocity: DVec2::ZERO,
            displacement: DVec2::ZERO,
            force: DVec2::ZERO,
            motion: Some(Motion {
                dir: g.entry_dir,
                program: p.clone(),
            }),
        });
        // Material below: walk from the inner wall (x = 0) to the outer wall (x = −W), a
        // quarter spacing clear of each wall.
        let a = DVec2::new(hi.x - 0.25 * dx, y);
        let b = DVec2::new(lo.x + 0.25 * dx, y);
        for (pos, n) in segment_particles(a, b, dx, p.layers) {
            bparts.push(BoundaryParticle {
                x: pos,
                x0: pos,
                v: DVec2::ZERO,
                normal: n,
                boundary: k,
                corner: false,
            });
            all_x.push(pos);
        }
    }
    mark_corners(&mut bparts, dx);
    world.spawn_batch(bparts);

    // Domain: the initial layout's bounding box grown by half its size on each side.
    let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
    for p in &all_x {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let margin = (hi - lo).max_element() * 0.5 + 4.0 * h;
    world.insert_resource(Domain {
        min: lo - DVec2::splat(margin),
        max: hi + DVec2::splat(margin),
    });

    let mut tracked = Tracked::default();
    for t in &sc.tracked {
        let at = DVec2::new(t.at.0, t.at.1);
        let (row, _) = all_x[..id as usize]
            .iter()
            .enumerate()
            .map(|(i, p)| (i, (*p - at).length_squared()))
            .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
        tracked.0.push((t.name.clone(), row));
    }

    world.insert_resource(SimConfig {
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
        wall_range: nm.wall_range_over_dx * dx,
        wall_friction: nm.wall_friction,
        body_friction: nm.body_friction,
        time_scale,
        dt_collapse_fraction: nm.dt_collapse_fraction,
        gradient_correction: nm.gradient_correction,
        density_diffusion: nm.density_diffusion,
        damage_smoothing: nm.damage_smoothing * kernel.h,
        damage_coupled: nm.damage_coupling.invalidates(),
        damage_softens: nm.damage_coupling.softens(),
        debris: crate::schedule::plan(ls).has("repulsion"),
        debris_damping: nm.debris_damping,
        reorder_every: nm.reorder_every,
        simd: nm.simd && cfg!(target_arch = "x86_64"),
        avx2: nm.simd && nm.avx2 && has_avx2(),
        avx512: nm.simd && nm.avx2 && nm.avx512 && has_avx2() && has_avx512(),
    });
    let columns = crate::systems::reorder::ParticleColumns::core(&mut world);
    world.insert_resource(columns);
    world.insert_resource(SimClock::default());
    world.insert_resource(table);
    world.insert_resource(bodies);
    world.insert_resource(boundaries);
    world.insert_resource(NeighborList::default());
    world.insert_resource(BoundarySnapshot::default());
    world.insert_resource(SimError::default());
    world.init_resource::<crate::systems::momentum::MomentumRecords>();
    world.init_resource::<crate::systems::damage::DamageLog>();
    world.init_resource::<crate::systems::damage_state::DamageState>();
    world.insert_resource(tracked);
    if let Some(g) = die {
        world.insert_resource(Die(g));
        world.insert_resource(crate::systems::wall_guard::WallGuard::default());
    }
    world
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
    use crate::scene::Rect;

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
