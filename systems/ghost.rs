//! Ghost (mirror) walls (`numerics.wall_model: Ghost`): walls that enter the SPH sums.
//!
//! Every valid particle j within 2h + skin of a wall surface gets an image reflected across
//! it (Libersky et al., J. Comput. Phys. 109 (1993) 67; Randles & Libersky, CMAME 139 (1996)
//! 375): x_g = x_j − 2d n (d the distance to the surface, n the wall normal into the
//! material), the same mass, density and pressure, the deviatoric and artificial stress
//! reflected (τ_g = R τ_j R, R = I − 2nnᵀ, τ_zz unchanged) and the velocity reflected about
//! the wall's velocity v_w for free slip, v_g = v_j − 2((v_j − v_w)·n) n. The images enter, for
//! each real particle i of the source's body, the density rate (5), the velocity gradient (7,
//! 8) and the momentum and energy sums (17, 18), artificial viscosity and artificial stress
//! included, as one-sided pair terms: the image is not integrated.
//!
//! **Walls.** Every boundary surface is a list of straight segments ([`WallSeg`]): a plain
//! boundary's segments, the die's two walls (the polylines of [`crate::die::DieGeometry`],
//! arcs in 2° steps, so an arc reflects across its local chord) and the punch face (the line
//! of its first row of particles, across the entry channel, moving with the punch).
//!
//! **Which images.** For a source j, every segment onto which it projects (within the
//! segment, or a short way past an end where the next segment joins it smoothly, turning by
//! less than 30°) at a distance 0 < d < 2h + skin is a candidate: j *faces* that wall. The
//! candidates are taken nearest first; one whose normal is within 30° of an accepted one's is
//! dropped (a smooth joint reflects once). Two accepted walls at a right angle (the outer
//! corner's 90° pocket, the punch face against a channel wall) also give the double image,
//! reflected across both (the four images of a right-angled pocket tile the plane).
//!
//! **Which pairs.** Particle i sums the image of j across a wall only if i faces that wall
//! too (both walls for a double image). The rule is symmetric in i and j, so the pair (i, j′)
//! is in the sums exactly when its mirror (j, i′) is, and the images' one-sided power sums
//! to zero in the wall's frame (below). At the re-entrant inner corner (270° of material) it
//! also fills the steel quadrant exactly once: a particle of the entry channel faces only
//! the entry wall and sees the images of the entry channel's particles, which fill the
//! quadrant; one of the exit channel likewise; one in the crossing zone below the corner
//! faces neither and sees none (a free-surface-like corner of its kernel, as with the
//! penalty). A first version kept the images on their own side of the corner's bisector
//! instead: it broke the mirror symmetry and made 3.4 % of the punch's work in the Segal
//! billet (dx = 0.5 mm), against 3·10⁻⁵ with the symmetric rule.
//!
//! **Unilateral** (`numerics.ghost_unilateral`, default on): a mirror wall also pulls (the
//! image of a particle that leaves the wall follows it the other way): a block dropped on
//! it stuck, and in the Segal billet the top rows of the exit channel were held at the
//! inner wall in tension. A pair whose normal stress across the wall, σ_nn,i + σ_nn,j (the
//! image's is its source's), is tensile leaves all the sums this step (the decision is taken
//! once, in [`ghost_rates`], and [`ghost_forces`] follows it): the condition is symmetric in
//! the pair, so the energy argument holds.
//!
//! **Lists.** The images and, per particle, the images within 2h + skin are rebuilt with the
//! Verlet lists, and also when the particles and the walls have moved far enough for a pair
//! to close in by more than the skin (2 d₁ + 2 b₁ > skin, d₁ the largest particle and b₁
//! the largest wall displacement since the build: an image moves with its source and twice
//! its wall). Each row sums its images in image order (one-sided gather, no scatter), so
//! the sums have the same bits on any number of threads.
//!
//! **Forces and energy.** The wall's reaction is minus the sum of the image forces on the
//! real particles (a double image's goes to the moving wall of its two); the punch force and
//! the punch's work in the energy audit come from it. A frictionless wall at rest does no
//! work: for every image pair (i, j′) its mirror (j, i′) is in the sums, so the one-sided
//! power Σ F·vᵢ + the internal-energy terms of the images sum to zero in the wall's frame,
//! and the viscous heat and the artificial stress's power are booked with the factor ½ of
//! the symmetric pair.
//!
//! Not with `numerics.gradient_correction` (the images would need the correction matrix;
//! the scene check refuses it). An image enters only the sums of its source's body, also
//! with a bonded interface: a can of two or more rows keeps the core beyond 2h of the
//! images of the can (fe_can: the core's first row 1.25 mm from the die wall, 2h = 1.5 mm at
//! dx = 0.5 mm, and the can's images lie behind the wall).

use crate::components::{
    Acceleration, Damage, Density, Energy, Kinematics, Material, Particle, StrainRate, Stress,
};
use crate::particle_table;
use crate::resources::{Boundaries, NeighborList, SimClock, SimConfig};
use crate::systems::momentum::viscosity;
use bevy_ecs::prelude::*;
use glam::DVec2;
use rayon::prelude::*;
use std::collections::HashMap;

/// Joints turning by less than this are smooth (one image across the nearer segment).
const SMOOTH_DEG: f64 = 30.0;
/// |n₁·n₂| below this: two walls at a right angle (a double image).
const RIGHT_ANGLE_DOT: f64 = 0.1;
/// No second wall for an image.
const NONE: u32 = u32::MAX;

/// One straight piece of a wall surface, at the boundary's zero displacement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallSeg {
    /// Start, m.
    pub a: DVec2,
    /// End, m.
    pub b: DVec2,
    /// Unit normal into the material.
    pub n: DVec2,
    /// The boundary it belongs to ([`crate::resources::Boundaries`] index).
    pub boundary: u16,
    /// How far a source may project past the start (past the end), m: 2h + skin where the
    /// previous (next) segment joins smoothly, 0 at a sharp corner or an open end.
    pub ext: [f64; 2],
    /// Length over which the image pairs fade in from the start (the end), m: a sharp joint
    /// that turns away from the material (a re-entrant corner) with
    /// `numerics.ghost_corner_taper`, else 0.
    pub taper: [f64; 2],
}

impl WallSeg {
    /// A segment of boundary `boundary` with its normal; ends sharp until [`join_smooth`].
    pub fn new(a: DVec2, b: DVec2, n: DVec2, boundary: u16) -> Self {
        WallSeg {
            a,
            b,
            n: n.normalize(),
            boundary,
            ext: [0.0; 2],
            taper: [0.0; 2],
        }
    }
}

/// Marks the re-entrant sharp joints of a chain (the wall turns away from the material by
/// more than 30°): image pairs fade in over `len` from them.
pub fn taper_reentrant(chain: &mut [WallSeg], len: f64) {
    let cos = SMOOTH_DEG.to_radians().cos();
    for k in 1..chain.len() {
        let joined = chain[k - 1].b.distance(chain[k].a) < 1e-9 * (1.0 + chain[k].a.length());
        let dir = (chain[k].b - chain[k].a).normalize_or_zero();
        if joined && chain[k - 1].n.dot(chain[k].n) <= cos && dir.dot(chain[k - 1].n) < 0.0 {
            chain[k - 1].taper[1] = len;
            chain[k].taper[0] = len;
        }
    }
}

/// Marks the smooth joints of a chain of consecutive segments (the end of one is the start
/// of the next): joints turning by less than 30° let a source project `reach` past them.
pub fn join_smooth(chain: &mut [WallSeg], reach: f64) {
    let cos = SMOOTH_DEG.to_radians().cos();
    for k in 1..chain.len() {
        let joined = chain[k - 1].b.distance(chain[k].a) < 1e-9 * (1.0 + chain[k].a.length());
        if joined && chain[k - 1].n.dot(chain[k].n) > cos {
            chain[k - 1].ext[1] = reach;
            chain[k].ext[0] = reach;
        }
    }
}

/// An image: its source row and the wall(s) it is reflected across.
#[derive(Clone, Copy, Debug)]
struct Image {
    src: u32,
    s1: u32,
    s2: u32,
}

/// An image's state this step.
#[derive(Clone, Copy, Debug, Default)]
struct ImageState {
    /// The reflection x_g = Q x_j + c (row-major 2×2).
    q: [f64; 4],
    x: DVec2,
    v: DVec2,
    /// Boundary that takes its reaction.
    boundary: u16,
    ok: bool,
}

/// The ghost walls: their segments, the images and each row's images.
#[derive(Resource, Default)]
pub struct GhostWalls {
    /// Segments at zero displacement.
    pub segs: Vec<WallSeg>,
    /// Current segments (start, end, wall velocity).
    cur: Vec<(DVec2, DVec2, DVec2)>,
    images: Vec<Image>,
    state: Vec<ImageState>,
    /// Row i's images: `idx[start[i]..start[i + 1]]`.
    start: Vec<u32>,
    idx: Vec<u32>,
    /// Rows with at least one listed image.
    rows: Vec<u32>,
    /// Per entry of `idx`: the pair is in the sums this step (not pulling on the wall; set
    /// by [`ghost_rates`], read by [`ghost_forces`]).
    on: Vec<bool>,
    x_build: Vec<DVec2>,
    disp_build: Vec<DVec2>,
    at_rebuild: Option<u64>,
    /// Image-list builds so far.
    pub builds: u64,
    /// Debug: ∫ power of the image pairs in their wall's frame, per kind.
    pub debug: [f64; 8],
    /// The walls only push (`numerics.ghost_unilateral`, default on).
    pub unilateral: bool,
}

impl GhostWalls {
    /// Ghost walls of these segments.
    pub fn new(segs: Vec<WallSeg>, unilateral: bool) -> Self {
        GhostWalls {
            segs,
            unilateral,
            ..Default::default()
        }
    }

    /// Images listed at the last build.
    pub fn image_count(&self) -> usize {
        self.images.len()
    }

    /// Images valid this step.
    pub fn active_images(&self) -> usize {
        self.state.iter().filter(|s| s.ok).count()
    }
}

#[inline(always)]
fn reflect_q(n: DVec2) -> [f64; 4] {
    [
        1.0 - 2.0 * n.x * n.x,
        -2.0 * n.x * n.y,
        -2.0 * n.x * n.y,
        1.0 - 2.0 * n.y * n.y,
    ]
}

#[inline(always)]
fn mul(a: &[f64; 4], b: &[f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] + a[1] * b[2],
        a[0] * b[1] + a[1] * b[3],
        a[2] * b[0] + a[3] * b[2],
        a[2] * b[1] + a[3] * b[3],
    ]
}

#[inline(always)]
fn apply(q: &[f64; 4], v: DVec2) -> DVec2 {
    DVec2::new(q[0] * v.x + q[1] * v.y, q[2] * v.x + q[3] * v.y)
}

/// Q S Qᵀ for a symmetric S given row-major.
#[inline(always)]
fn conj(q: &[f64; 4], s: &[f64; 4]) -> [f64; 4] {
    let qt = [q[0], q[2], q[1], q[3]];
    mul(&mul(q, s), &qt)
}

/// (d, t) of `x` against segment (a, b) with normal n: the signed distance along n and the
/// arc length of its projection from a.
#[inline(always)]
fn project(x: DVec2, a: DVec2, b: DVec2, n: DVec2) -> (f64, f64, f64) {
    let ab = b - a;
    let len = ab.length();
    let rel = x - a;
    (rel.dot(n), rel.dot(ab) / len, len)
}

impl GhostWalls {
    /// Whether source position `x` is on the material side of segment `s` and projects onto
    /// it (or past a smooth end): its distance then.
    #[inline(always)]
    fn facing(&self, s: usize, x: DVec2) -> Option<f64> {
        self.facing_within(s, x, 0.0)
    }

    /// [`facing`](Self::facing) with the segment grown by `margin` at both ends and toward
    /// the steel (the build's test, so that a source that comes to face the wall before
    /// the next build has its image listed).
    #[inline(always)]
    fn facing_within(&self, s: usize, x: DVec2, margin: f64) -> Option<f64> {
        let (a, b, _) = self.cur[s];
        let (d, t, len) = project(x, a, b, self.segs[s].n);
        let e = self.segs[s].ext;
        (d > -margin && t >= -e[0] - margin && t <= len + e[1] + margin).then_some(d)
    }

    /// The fade-in weight of `x` on segment s near a re-entrant corner (1 elsewhere): a
    /// smoothstep of the distance of its projection from the tapered end.
    #[inline(always)]
    fn taper(&self, s: usize, x: DVec2) -> f64 {
        let tp = self.segs[s].taper;
        if tp == [0.0; 2] {
            return 1.0;
        }
        let (a, b, _) = self.cur[s];
        let (_, t, len) = project(x, a, b, self.segs[s].n);
        let mut w = 1.0;
        for (u, l) in [(t, tp[0]), (len - t, tp[1])] {
            if l > 0.0 {
                let q = (u / l).clamp(0.0, 1.0);
                w *= q * q * (3.0 - 2.0 * q);
            }
        }
        w
    }

    /// The reflection across segment s: (Q, c, c_v) with x_g = Q x + c, v_g = Q v + c_v.
    #[inline(always)]
    fn reflection(&self, s: usize) -> ([f64; 4], DVec2, DVec2) {
        let n = self.segs[s].n;
        let (a, _, vw) = self.cur[s];
        (reflect_q(n), 2.0 * a.dot(n) * n, 2.0 * vw.dot(n) * n)
    }

    /// The images of source `j` at `x` (pushed to `out`).
    fn images_of(&self, j: usize, x: DVec2, reach: f64, margin: f64, out: &mut Vec<Image>) {
        let mut cands: Vec<(f64, usize)> = (0..self.segs.len())
            .filter_map(|s| {
                self.facing_within(s, x, margin)
                    .filter(|&d| d < reach)
                    .map(|d| (d, s))
            })
            .collect();
        cands.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let cos = SMOOTH_DEG.to_radians().cos();
        let mut acc: Vec<usize> = Vec::new();
        for (_, s) in cands {
            if acc
                .iter()
                .all(|&a| self.segs[a].n.dot(self.segs[s].n) <= cos)
            {
                acc.push(s);
            }
        }
        for &s in &acc {
            out.push(Image {
                src: j as u32,
                s1: s as u32,
                s2: NONE,
            });
        }
        for (p, &s1) in acc.iter().enumerate() {
            for &s2 in &acc[p + 1..] {
                if self.segs[s1].n.dot(self.segs[s2].n).abs() < RIGHT_ANGLE_DOT {
                    out.push(Image {
                        src: j as u32,
                        s1: s1 as u32,
                        s2: s2 as u32,
                    });
                }
            }
        }
    }

    /// The state of image `im` this step from its source's position and velocity (`ok`:
    /// the source faces its wall(s); with `raw`, the reflection whatever the source faces).
    fn state_of(
        &self,
        im: &Image,
        xj: DVec2,
        vj: DVec2,
        bounds: &Boundaries,
        raw: bool,
    ) -> ImageState {
        let s1 = im.s1 as usize;
        if !raw && self.facing(s1, xj).is_none() {
            return ImageState::default();
        }
        let (q1, c1, cv1) = self.reflection(s1);
        if im.s2 == NONE {
            let x = apply(&q1, xj) + c1;
            return ImageState {
                q: q1,
                x,
                v: apply(&q1, vj) + cv1,
                boundary: self.segs[s1].boundary,
                ok: true,
            };
        }
        let s2 = im.s2 as usize;
        if !raw && self.facing(s2, xj).is_none() {
            return ImageState::default();
        }
        let (q2, c2, cv2) = self.reflection(s2);
        let q = mul(&q2, &q1);
        let (b1, b2) = (self.segs[s1].boundary, self.segs[s2].boundary);
        let moving = |b: u16| {
            bounds
                .0
                .get(b as usize)
                .map_or(0.0, |i| i.velocity.length())
        };
        ImageState {
            q,
            x: apply(&q2, apply(&q1, xj) + c1) + c2,
            v: apply(&q2, apply(&q1, vj) + cv1) + cv2,
            boundary: if moving(b2) > moving(b1) { b2 } else { b1 },
            ok: true,
        }
    }
}

/// Moves the walls with their boundaries, rebuilds the images and each row's list when
/// needed, and sets every image's state for this step.
pub fn ghost_images(
    q: Query<(&Kinematics, &Particle, &Damage)>,
    nl: Res<NeighborList>,
    cfg: Res<SimConfig>,
    bounds: Res<Boundaries>,
    mut gw: ResMut<GhostWalls>,
) {
    let Ok(mut it) = q.contiguous_iter() else {
        return;
    };
    let Some((kin, part, dmg)) = it.next() else {
        return;
    };
    let gw = &mut *gw;
    let n = kin.len();
    gw.cur = gw
        .segs
        .iter()
        .map(|s| {
            let b = &bounds.0[s.boundary as usize];
            (s.a + b.displacement, s.b + b.displacement, b.velocity)
        })
        .collect();
    let disp: Vec<DVec2> = bounds.0.iter().map(|b| b.displacement).collect();
    let reach = cfg.kernel.support2().sqrt() + cfg.skin;
    let rebuild = gw.at_rebuild != Some(nl.rebuilds)
        || gw.x_build.len() != n
        || gw.disp_build.len() != disp.len()
        || {
            let d1 = kin
                .par_iter()
                .zip(gw.x_build.par_iter())
                .map(|(k, x0)| (k.x - *x0).length())
                .filter(|d| !d.is_nan())
                .reduce(|| 0.0, f64::max);
            let b1 = disp
                .iter()
                .zip(&gw.disp_build)
                .map(|(d, d0)| (*d - *d0).length())
                .fold(0.0, f64::max);
            2.0 * d1 + 2.0 * b1 > cfg.skin
        };
    if rebuild {
        // The images of every valid particle near a wall, in row order.
        let per: Vec<Vec<Image>> = (0..n)
            .into_par_iter()
            .map(|j| {
                let mut v = Vec::new();
                if dmg[j].valid && kin[j].x.is_finite() {
                    gw.images_of(j, kin[j].x, reach, cfg.skin, &mut v);
                }
                v
            })
            .collect();
        gw.images = per.into_iter().flatten().collect();
        // Image positions now, in a grid of cells of the list radius.
        let pos: Vec<DVec2> = gw
            .images
            .iter()
            .map(|im| {
                gw.state_of(im, kin[im.src as usize].x, DVec2::ZERO, &bounds, true)
                    .x
            })
            .collect();
        let inv = 1.0 / reach;
        let cell = |x: DVec2| ((x.x * inv).floor() as i64, (x.y * inv).floor() as i64);
        let mut grid: HashMap<(i64, i64), Vec<u32>> = HashMap::new();
        for (g, x) in pos.iter().enumerate() {
            if x.is_finite() {
                grid.entry(cell(*x)).or_default().push(g as u32);
            }
        }
        let r2 = reach * reach;
        let images = &gw.images;
        let lists: Vec<Vec<u32>> = (0..n)
            .into_par_iter()
            .map(|i| {
                let mut v = Vec::new();
                if !dmg[i].valid || grid.is_empty() {
                    return v;
                }
                let xi = kin[i].x;
                let (cx, cy) = cell(xi);
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        if let Some(c) = grid.get(&(cx + dx, cy + dy)) {
                            for &g in c {
                                let src = images[g as usize].src as usize;
                                if part[src].body == part[i].body
                                    && (xi - pos[g as usize]).length_squared() < r2
                                {
                                    v.push(g);
                                }
                            }
                        }
                    }
                }
                v.sort_unstable();
                v
            })
            .collect();
        gw.start.clear();
        gw.start.push(0);
        gw.idx.clear();
        gw.rows.clear();
        for (i, l) in lists.into_iter().enumerate() {
            if !l.is_empty() {
                gw.rows.push(i as u32);
            }
            gw.idx.extend(l);
            gw.start.push(gw.idx.len() as u32);
        }
        gw.x_build = kin.iter().map(|k| k.x).collect();
        gw.disp_build = disp;
        gw.at_rebuild = Some(nl.rebuilds);
        gw.builds += 1;
    }
    let states: Vec<ImageState> = gw
        .images
        .par_iter()
        .map(|im| {
            let j = im.src as usize;
            if !dmg[j].valid {
                return ImageState::default();
            }
            gw.state_of(im, kin[j].x, kin[j].v, &bounds, false)
        })
        .collect();
    gw.state = states;
}

/// Visits row `i`'s images inside the kernel support: `pair(p, g, j, xᵢg, vᵢg, W, (dW/dr)/r)`
/// (`p` the entry in `idx`, `g` the image, `j` its source).
///
/// A pair with the image of j across a wall counts only if i faces that wall too (for a
/// double image, both walls): the condition is symmetric in i and j, so the pair (i, j′) is
/// in the sums exactly when its mirror (j, i′) is, and the images' one-sided power sums to
/// zero in the wall's frame. At a re-entrant corner it also fills the steel once: a
/// particle faces at most one of the two walls there.
#[inline(always)]
fn image_pairs(
    i: usize,
    gw: &GhostWalls,
    kin: &[Kinematics],
    k: crate::kernel::CubicSpline,
    mut pair: impl FnMut(usize, usize, usize, DVec2, DVec2, f64, f64, f64),
) {
    let r2max = k.support2();
    let (xi, vi) = (kin[i].x, kin[i].v);
    let list = &gw.idx[gw.start[i] as usize..gw.start[i + 1] as usize];
    if list.is_empty() {
        return;
    }
    // The walls i faces (a few at most).
    let mut faces = [u32::MAX; 4];
    let mut nf = 0;
    for (s, _) in gw.segs.iter().enumerate() {
        if nf < faces.len() && gw.facing(s, xi).is_some() {
            faces[nf] = s as u32;
            nf += 1;
        }
    }
    let faces = &faces[..nf];
    let p0 = gw.start[i] as usize;
    for (p, &g) in (p0..).zip(list) {
        let g = g as usize;
        let s = &gw.state[g];
        if !s.ok {
            continue;
        }
        let im = &gw.images[g];
        if !faces.contains(&im.s1) || (im.s2 != NONE && !faces.contains(&im.s2)) {
            continue;
        }
        let xig = xi - s.x;
        let r2 = xig.length_squared();
        if r2 >= r2max {
            continue;
        }
        let (w, f) = k.w_and_f(r2);
        let j = gw.images[g].src as usize;
        // Symmetric in i and j, as the facing rule.
        let mut wt = gw.taper(im.s1 as usize, xi) * gw.taper(im.s1 as usize, kin[j].x);
        if im.s2 != NONE {
            wt *= gw.taper(im.s2 as usize, xi) * gw.taper(im.s2 as usize, kin[j].x);
        }
        if wt == 0.0 {
            continue;
        }
        pair(p, g, j, xig, vi - s.v, w, f, wt);
    }
}

/// The images' terms of the continuity equation (5) and the velocity gradient (7, 8).
pub fn ghost_rates(
    mut q: Query<(
        &Kinematics,
        &Particle,
        &Material,
        &Damage,
        &Stress,
        &mut Density,
        &mut StrainRate,
    )>,
    mut gw: ResMut<GhostWalls>,
    cfg: Res<SimConfig>,
    clock: Res<SimClock>,
) {
    let Some((kin, part, mat, dmg, st, mut den, mut sr)) = particle_table!(q) else {
        return;
    };
    if gw.start.len() != kin.len() + 1 {
        return;
    }
    let k = cfg.kernel;
    let dt = clock.dt_prev;
    // σ_nn of a particle across a wall of normal n, Pa.
    let snn = |i: usize, n: DVec2| {
        let t = &st[i].tau;
        let p = den[i].p;
        (t[0] - p) * n.x * n.x + 2.0 * t[3] * n.x * n.y + (t[1] - p) * n.y * n.y
    };
    let unilateral = gw.unilateral;
    let gwr = &*gw;
    type Rates = ([f64; 4], f64, Vec<(usize, bool)>);
    let sums: Vec<Option<Rates>> = gwr
        .rows
        .par_iter()
        .map(|&i| {
            let i = i as usize;
            if !dmg[i].valid {
                return None;
            }
            let mut l = [0.0; 4];
            let mut div = 0.0;
            let mut flags = Vec::new();
            image_pairs(i, gwr, kin, k, |p, gi, j, xig, vig, _, f, wt| {
                // A wall only pushes: a pair whose normal stress (i's and the image's, the
                // source's reflected) is tensile across the wall leaves the sums, as its
                // mirror does (the same σ_nn sum).
                if unilateral {
                    let im = &gwr.images[gi];
                    let pulls = |s: u32| {
                        let n = gwr.segs[s as usize].n;
                        snn(i, n) + snn(j, n) > 0.0
                    };
                    if pulls(im.s1) || (im.s2 != NONE && pulls(im.s2)) {
                        flags.push((p, false));
                        return;
                    }
                }
                let g = xig * (f * wt);
                let m = part[j].mass;
                let vol = m / den[j].rho;
                div += m * vig.dot(g);
                l[0] -= vol * vig.x * g.x;
                l[1] -= vol * vig.x * g.y;
                l[2] -= vol * vig.y * g.x;
                l[3] -= vol * vig.y * g.y;
            });
            Some((l, div, flags))
        })
        .collect();
    let den = den.bypass_change_detection();
    let sr = sr.bypass_change_detection();
    let gw = &mut *gw;
    gw.on.clear();
    gw.on.resize(gw.idx.len(), true);
    for (&i, s) in gw.rows.iter().zip(sums) {
        let i = i as usize;
        let Some((l, div, flags)) = s else {
            continue;
        };
        for (p, on) in flags {
            gw.on[p] = on;
        }
        crate::systems::bonded::add_rates(&mut den[i], &mut sr[i], &mat[i], dt, div, &l);
    }
}

/// The images' terms of the momentum (17) and energy (18) equations, and the walls' reaction.
#[allow(clippy::type_complexity)]
pub fn ghost_forces(
    mut q: Query<(
        &Kinematics,
        &Particle,
        &Material,
        &Density,
        &Stress,
        &Damage,
        &mut Acceleration,
        &mut Energy,
    )>,
    mut gw: ResMut<GhostWalls>,
    cfg: Res<SimConfig>,
    clock: Res<SimClock>,
    mut bounds: ResMut<Boundaries>,
    mut art_work: Option<ResMut<crate::resources::ArtificialStressWork>>,
) {
    let Some((kin, part, mat, den, st, dmg, mut acc, mut en)) = particle_table!(q) else {
        return;
    };
    if gw.start.len() != kin.len() + 1 {
        return;
    }
    let k = cfg.kernel;
    let h = k.h;
    let art = cfg.art_eps > 0.0;
    let inv_wdx = 1.0 / cfg.w_dx;
    let nb = bounds.0.len();
    // σ/ρ² and R/ρ² of a particle (row-major xx, xy, yx, yy).
    let s_of = |i: usize| {
        let (p, t) = (den[i].p, &st[i].tau);
        let r2 = 1.0 / (den[i].rho * den[i].rho);
        [(t[0] - p) * r2, t[3] * r2, t[3] * r2, (t[1] - p) * r2]
    };
    let r_of = |i: usize| {
        let a = &st[i].art;
        [a[0], a[2], a[2], a[1]]
    };
    /// Reactions of one row on up to four boundaries (a row meets at most three walls).
    type React = [(u16, DVec2); 4];
    type Row = (DVec2, f64, f64, React, [f64; 8]);
    let dbg = std::env::var("ECAP_GHOST_POWER").is_ok();
    let terms: Vec<Option<Row>> = gw
        .rows
        .par_iter()
        .map(|&i| {
            let i = i as usize;
            if !dmg[i].valid {
                return None;
            }
            let rhoi = den[i].rho;
            let (si, ri) = (s_of(i), r_of(i));
            let mut a = DVec2::ZERO;
            let mut de = 0.0;
            let mut de_art = 0.0;
            let mut react: React = [(u16::MAX, DVec2::ZERO); 4];
            let mut pw = [0.0; 8];
            image_pairs(i, &gw, kin, k, |p, g, j, xig, vig, w, f, wt| {
                if gw.on.get(p) == Some(&false) {
                    return;
                }
                let gs = &gw.state[g];
                // The fade-in weight scales the kernel gradient of the pair.
                let grad = xig * (f * wt);
                let sj = conj(&gs.q, &s_of(j));
                let mut s = [0.0; 4];
                for c in 0..4 {
                    s[c] = si[c] + sj[c];
                }
                if art {
                    let x = w * inv_wdx;
                    let fa = if cfg.art_n == 4.0 {
                        let x2 = x * x;
                        x2 * x2
                    } else {
                        x.powf(cfg.art_n)
                    };
                    let rj = conj(&gs.q, &r_of(j));
                    let mut ag = DVec2::ZERO;
                    for c in 0..4 {
                        let t = fa * (ri[c] + rj[c]);
                        s[c] += t;
                        ag[c / 2] += t * grad[c % 2];
                    }
                    de_art += 0.5 * part[j].mass * vig.dot(ag);
                }
                let pv = viscosity(
                    [vig.x, vig.y],
                    [xig.x, xig.y],
                    h,
                    0.5 * (mat[i].c0 + mat[j].c0),
                    0.5 * (rhoi + den[j].rho),
                    cfg.alpha,
                    cfg.beta,
                );
                s[0] -= pv;
                s[3] -= pv;
                let mj = part[j].mass;
                let ag =
                    mj * DVec2::new(s[0] * grad.x + s[1] * grad.y, s[2] * grad.x + s[3] * grad.y);
                a += ag;
                de += 0.5 * mj * pv * vig.dot(grad);
                if dbg {
                    let im = &gw.images[g];
                    let kind = if im.s2 != NONE {
                        5
                    } else {
                        (im.s1 as usize).min(4)
                    };
                    let vw = bounds.0[gs.boundary as usize].velocity;
                    let vrel = kin[i].v - vw;
                    let vol = mj / den[j].rho;
                    let pr = den[i].p / (rhoi * rhoi);
                    let t = &st[i].tau;
                    let lg = [
                        -vol * vig.x * grad.x,
                        -vol * vig.y * grad.y,
                        -0.5 * vol * (vig.x * grad.y + vig.y * grad.x),
                    ];
                    let ie = pr * mj * vig.dot(grad)
                        + (t[0] * lg[0] + t[1] * lg[1] + 2.0 * t[3] * lg[2]) / rhoi;
                    let pm = part[i].mass;
                    pw[kind] += pm * (ag.dot(vrel) + ie + 0.5 * mj * pv * vig.dot(grad));
                    pw[6] += pm * ag.dot(vw);
                    pw[7] += pm * ag.dot(vrel);
                }
                let slot = react
                    .iter()
                    .position(|(b, _)| *b == gs.boundary || *b == u16::MAX)
                    .expect("a row meets at most four boundaries");
                react[slot].0 = gs.boundary;
                react[slot].1 -= part[i].mass * ag;
            });
            Some((a, de, de_art, react, pw))
        })
        .collect();
    let acc = acc.bypass_change_detection();
    let en = en.bypass_change_detection();
    let mut forces = vec![DVec2::ZERO; nb];
    let mut power = 0.0;
    let mut dpw = [0.0; 8];
    for (&i, t) in gw.rows.iter().zip(terms) {
        let i = i as usize;
        if let Some((a, de, de_art, react, pw)) = t {
            for c in 0..8 {
                dpw[c] += pw[c];
            }
            acc[i].a += a;
            en[i].de += de;
            en[i].de_art += de_art;
            power += part[i].mass * de_art;
            for (b, f) in react {
                if b != u16::MAX {
                    forces[b as usize] += f;
                }
            }
        }
    }
    if let Some(art_work) = art_work.as_deref_mut() {
        art_work.power += power;
    }
    if dbg {
        let dt = clock.dt;
        let gw = &mut *gw;
        for (d, p) in gw.debug.iter_mut().zip(dpw) {
            *d += p * dt;
        }
        if clock.step.is_multiple_of(2000) {
            eprintln!("ghost debug t {:.4e}: {:?}", clock.t, gw.debug);
        }
    }
    for (info, f) in bounds.0.iter_mut().zip(forces) {
        info.force += f;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn walls(segs: Vec<WallSeg>) -> GhostWalls {
        let mut gw = GhostWalls::new(segs, true);
        gw.cur = gw.segs.iter().map(|s| (s.a, s.b, DVec2::ZERO)).collect();
        gw
    }

    /// The 90° die's walls: the inner wall (0, 1) → (0, 0) → (1, 0), material on its left
    /// seen from... (x < 0 above, y < 0 right), and the outer wall x = −1, y = −1.
    fn die() -> GhostWalls {
        let w = 1.0;
        walls(vec![
            WallSeg::new(DVec2::new(0.0, 3.0), DVec2::ZERO, DVec2::new(-1.0, 0.0), 0),
            WallSeg::new(DVec2::ZERO, DVec2::new(3.0, 0.0), DVec2::new(0.0, -1.0), 0),
            WallSeg::new(
                DVec2::new(-w, 3.0),
                DVec2::new(-w, -w),
                DVec2::new(1.0, 0.0),
                0,
            ),
            WallSeg::new(
                DVec2::new(-w, -w),
                DVec2::new(3.0, -w),
                DVec2::new(0.0, 1.0),
                0,
            ),
        ])
    }

    fn images(gw: &GhostWalls, x: DVec2) -> Vec<DVec2> {
        let mut v = Vec::new();
        gw.images_of(0, x, 0.3, 0.0, &mut v);
        let b = Boundaries(vec![crate::resources::BoundaryInfo {
            name: "die".into(),
            velocity: DVec2::ZERO,
            displacement: DVec2::ZERO,
            force: DVec2::ZERO,
            motion: None,
        }]);
        v.iter()
            .map(|im| gw.state_of(im, x, DVec2::ZERO, &b, false))
            .filter(|s| s.ok)
            .map(|s| s.x)
            .collect()
    }

    #[test]
    fn outer_corner_pocket_has_two_images_and_the_double_one() {
        let g = die();
        let x = DVec2::new(-0.9, -0.8);
        let im = images(&g, x);
        assert_eq!(im.len(), 3, "{im:?}");
        assert!(
            im.iter()
                .any(|p| (*p - DVec2::new(-1.1, -0.8)).length() < 1e-12)
        );
        assert!(
            im.iter()
                .any(|p| (*p - DVec2::new(-0.9, -1.2)).length() < 1e-12)
        );
        assert!(
            im.iter()
                .any(|p| (*p - DVec2::new(-1.1, -1.2)).length() < 1e-12)
        );
    }

    #[test]
    fn inner_corner_images_are_made_only_across_the_wall_a_particle_faces() {
        let g = die();
        // In the entry channel: reflected across x = 0 only.
        assert_eq!(
            images(&g, DVec2::new(-0.05, 0.1)),
            vec![DVec2::new(0.05, 0.1)]
        );
        assert_eq!(
            images(&g, DVec2::new(-0.1, 0.05)),
            vec![DVec2::new(0.1, 0.05)]
        );
        // Below the corner (the crossing zone): it faces neither inner wall, no image.
        assert!(images(&g, DVec2::new(-0.05, -0.05)).is_empty());
        // In the exit channel: reflected up.
        assert_eq!(
            images(&g, DVec2::new(0.1, -0.05)),
            vec![DVec2::new(0.1, 0.05)]
        );
        // A particle faces at most one of the two inner walls, so the steel quadrant is
        // filled once for each of them.
        let faces = |x: DVec2| (0..2).filter(|&s| g.facing(s, x).is_some()).count();
        for x in [(-0.05, 0.1), (-0.1, 0.05), (-0.05, -0.05), (0.1, -0.05)] {
            assert!(faces(DVec2::new(x.0, x.1)) <= 1);
        }
    }
}
