//! Neighbour search: a cell list builds Verlet lists (radius 2h + skin) that are kept across
//! steps until two particles, or a particle and a boundary particle, may have closed in by
//! more than the skin: the largest particle displacement since the build plus the larger of
//! the second largest and the largest boundary displacement (docs/physics.md §2.1). The cells
//! are half the list radius, searched two to each side, and a build tests each candidate once
//! (see `docs/decisions/0001-verlet-lists-and-cell-search.md`).
//!
//! Same-body pairs are listed once (`j > i`), and the pair passes (density, strain rate,
//! momentum) are symmetric: [`pair_pass`] visits each pair once, adds its contribution to
//! both particles and evaluates the kernel on the fly. Writes to `j` would race between
//! threads, so the particle rows are cut into fixed blocks of [`BLOCK`] rows, each block
//! accumulates into a private buffer spanning its rows up to its largest `j`, and
//! [`pair_finish`] adds the buffers that cover a particle. Blocks do not depend on the
//! thread count, so the sums (and the run) are the same on any number of threads.
//!
//! **Pair sums in lanes** (`numerics.simd`, default on x86-64; `numerics.avx2` and
//! `numerics.avx512` where the processor has those features, found at run time). The density
//! pass's arithmetic on the pairs inside the support and the momentum pass take a row's kept
//! pairs two at a time in SSE2 lanes, or four at a time in AVX lanes
//! ([`pair_pass_compact_rows`], [`pair_pass_active_rows`]). Each lane computes one pair with
//! the scalar code's expressions and no fused multiply-add; i's lane sums are added at the
//! row's end in the two-lane order, j's pair by pair, and the pairs left over go through the
//! narrower code. So the four-lane loops, and their AVX-512VL build, give the two-lane results
//! to the bit, the lanes agree with `simd: false` to round-off (`tests/simd.rs`), and every
//! x86-64 machine gives the same bits (SSE2 is the baseline of x86-64). The records
//! ([`PairRec`], `momentum::PairData`) are `repr(C)` groups of four f64, loaded whole and
//! transposed into the lanes ([`crate::kernel::x4::gather`], [`crate::kernel::x2::gather2`]);
//! j's sums are added by whole groups, the same terms in the same order. See
//! `docs/decisions/0004-pair-sums-in-lanes.md` and
//! `docs/decisions/0005-whole-records-in-whole-sums-out.md`.
//!
//! SPH pairs are only formed within one body and between valid particles (docs/physics.md
//! §2.1); each particle also lists the boundary particles within the list radius for the
//! penalty contact, the valid particles of other bodies for body contact, and the repulsion
//! candidates of [`crate::systems::repulsion`] (invalid particles near a valid one, every
//! particle near an invalid one) within the repulsion's range plus the skin, not the list
//! radius 2h + skin (see `docs/decisions/0009-contact-on-the-rows-that-can-act.md`). Debris
//! moves with the rest: the skin test covers it.
//!
//! Reference: L. Verlet, Phys. Rev. 159 (1967) 98 (neighbour lists with a skin).

use crate::components::{BoundaryParticle, Damage, Kinematics, Particle};
use crate::particle_table;
use crate::resources::{ActivePair, BoundarySnapshot, NeighborList, SimConfig};
use bevy_ecs::prelude::*;
use glam::DVec2;
use rayon::prelude::*;

/// Uniform grid over a set of points, searched `span` cells to each side of a point's cell.
struct Grid {
    origin: DVec2,
    inv_cell: f64,
    nx: usize,
    ny: usize,
    span: usize,
    /// Start of each cell in `order` (len nx·ny + 1).
    start: Vec<u32>,
    /// Point indices sorted by cell.
    order: Vec<u32>,
}

impl Grid {
    /// A grid of cells of size `radius / span`, so that every point within `radius` of a point
    /// lies in the (2 span + 1)² block of cells around it.
    fn new(points: &[DVec2], lo: DVec2, hi: DVec2, radius: f64, span: usize) -> Self {
        let cell = radius / span as f64;
        let nx = (((hi.x - lo.x) / cell).floor() as usize + 1).max(1);
        let ny = (((hi.y - lo.y) / cell).floor() as usize + 1).max(1);
        let inv_cell = 1.0 / cell;
        let mut grid = Grid {
            origin: lo,
            inv_cell,
            nx,
            ny,
            span,
            start: vec![0; nx * ny + 1],
            order: vec![0; points.len()],
        };
        let cells: Vec<u32> = points.iter().map(|p| grid.cell_of(*p) as u32).collect();
        for &c in &cells {
            grid.start[c as usize + 1] += 1;
        }
        for c in 0..nx * ny {
            grid.start[c + 1] += grid.start[c];
        }
        let mut fill = grid.start.clone();
        for (i, &c) in cells.iter().enumerate() {
            grid.order[fill[c as usize] as usize] = i as u32;
            fill[c as usize] += 1;
        }
        grid
    }

    #[inline(always)]
    fn coords(&self, p: DVec2) -> (usize, usize) {
        let cx = (((p.x - self.origin.x) * self.inv_cell) as isize).clamp(0, self.nx as isize - 1);
        let cy = (((p.y - self.origin.y) * self.inv_cell) as isize).clamp(0, self.ny as isize - 1);
        (cx as usize, cy as usize)
    }

    #[inline(always)]
    fn cell_of(&self, p: DVec2) -> usize {
        let (cx, cy) = self.coords(p);
        cy * self.nx + cx
    }

    /// Calls `f` for every point in the block of cells around `p`.
    #[inline(always)]
    fn for_near(&self, p: DVec2, mut f: impl FnMut(usize)) {
        self.for_near_slots(p, |s| f(self.order[s] as usize));
    }

    /// Calls `f` with the slot (position in `order`) of every point in the block of
    /// (2 span + 1)² cells around `p`, in the order of [`for_near`](Self::for_near): one run
    /// of consecutive slots per row of cells.
    #[inline(always)]
    fn for_near_slots(&self, p: DVec2, mut f: impl FnMut(usize)) {
        let (cx, cy) = self.coords(p);
        let k = self.span;
        for y in cy.saturating_sub(k)..=(cy + k).min(self.ny - 1) {
            let row = y * self.nx;
            let a = self.start[row + cx.saturating_sub(k)] as usize;
            let b = self.start[row + (cx + k).min(self.nx - 1) + 1] as usize;
            for s in a..b {
                f(s);
            }
        }
    }
}

/// Cells searched to each side of a particle's cell in the list build; the cell is the list
/// radius divided by this.
const SPAN: usize = 2;

/// Largest grid the search accepts; a larger one means particles have flown far apart, which
/// the diagnostics report first.
const MAX_CELLS: usize = 50_000_000;

fn bounds(a: &[DVec2], b: &[DVec2]) -> (DVec2, DVec2) {
    let mut lo = DVec2::splat(f64::INFINITY);
    let mut hi = DVec2::splat(f64::NEG_INFINITY);
    for p in a.iter().chain(b) {
        if p.is_finite() {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
    }
    (lo, hi)
}

/// Rebuilds the lists when needed.
pub fn neighbors(
    mut q: Query<(&Kinematics, &Particle, &Damage)>,
    bq: Query<(Entity, Ref<BoundaryParticle>)>,
    cfg: Res<SimConfig>,
    mut nl: ResMut<NeighborList>,
    mut snap: ResMut<BoundarySnapshot>,
) {
    // Boundary particles as flat arrays: the fixed attributes when the set changes, the
    // positions and velocities of the slots whose component changed since this system last
    // ran (only a moving boundary's; `move_boundaries` leaves a resting wall's untouched).
    // The slots hold the values a full copy would
    // (see `docs/decisions/0001-verlet-lists-and-cell-search.md`).
    let nb = bq.iter().len();
    // One pass: each slot's entity checked against the query's order, and copied if changed.
    let mut same_set = snap.entity.len() == nb;
    if same_set {
        let snap = &mut *snap;
        for (k, (e, b)) in bq.iter().enumerate() {
            if e != snap.entity[k] {
                same_set = false;
                break;
            }
            if b.is_changed() {
                snap.x[k] = b.x;
                snap.v[k] = b.v;
            }
        }
    }
    if !same_set {
        snap.n.clear();
        snap.boundary.clear();
        snap.corner.clear();
        snap.entity.clear();
        snap.x.clear();
        snap.v.clear();
        for (e, b) in bq.iter() {
            snap.n.push(b.normal);
            snap.boundary.push(b.boundary);
            snap.corner.push(b.corner);
            snap.entity.push(e);
            snap.x.push(b.x);
            snap.v.push(b.v);
        }
    }
    let Some((kin, part, dmg)) = particle_table!(q) else {
        return;
    };
    let n = kin.len();
    let radius = cfg.list_radius();

    // A listed pair can come within the support only once the two have moved closer by
    // more than the skin: particles i and j by at most d₁ + d₂ (the two largest particle
    // displacements since the build), a particle and a boundary particle by d₁ + b₁.
    let needs_rebuild = nl.dirty || nl.x_build.len() != n || nl.bx_build.len() != snap.x.len() || {
        let (d1, d2) = kin
            .par_iter()
            .zip(nl.x_build.par_iter())
            .map(|(k, x0)| ((k.x - *x0).length_squared(), 0.0))
            .reduce(|| (0.0, 0.0), top_two);
        let b1 = snap
            .x
            .iter()
            .zip(nl.bx_build.iter())
            .map(|(x, x0)| (*x - *x0).length_squared())
            .fold(0.0, f64::max);
        let (d1, d2, b1) = (d1.sqrt(), d2.sqrt(), b1.sqrt());
        d1 + d2.max(b1) > cfg.skin || !d1.is_finite()
    };

    if needs_rebuild {
        // The skin test covers the repulsion's candidates as it covers the SPH pairs.
        // Short lists only where particles can fail (the repulsion is in the schedule).
        let debris_radius = if cfg.debris {
            (crate::systems::repulsion::range(cfg.dx) + cfg.skin).min(radius)
        } else {
            0.0
        };
        let contact_radius = crate::systems::body_contact::range(cfg.dx) + cfg.skin;
        let wall_radius = crate::systems::wall_contact::reach(&cfg) + cfg.skin;
        rebuild(
            &mut nl,
            kin,
            part,
            dmg,
            &snap.x,
            [radius, debris_radius, contact_radius, wall_radius],
        );
    }
    // Positions have moved since the kernel values were stored.
    nl.active_fresh = false;
}

/// The two largest of two (largest, second largest) pairs; NaN propagates into the first.
fn top_two(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    if a.0.is_nan() || b.0.is_nan() {
        return (f64::NAN, 0.0);
    }
    let (hi, lo) = if a.0 >= b.0 { (a, b) } else { (b, a) };
    (hi.0, hi.1.max(lo.0))
}

/// A particle as the list build tests it, in cell order.
#[derive(Clone, Copy)]
struct Slot {
    x: DVec2,
    j: u32,
    body: u16,
    valid: bool,
}

fn rebuild(
    nl: &mut NeighborList,
    kin: &[Kinematics],
    part: &[Particle],
    dmg: &[Damage],
    bx: &[DVec2],
    [radius, debris_radius, contact_radius, wall_radius]: [f64; 4],
) {
    let n = kin.len();
    let x: Vec<DVec2> = kin.iter().map(|k| k.x).collect();
    let (lo, hi) = bounds(&x, bx);
    // Cells of half the list radius, searched two to each side: 25 cells of (r/2)² hold
    // 25/36 of the candidates of 9 cells of r² (see the module doc).
    let mut search = radius;
    let span = SPAN;
    // Guard against a grid too large to allocate (far-flung particles).
    while ((hi.x - lo.x) * span as f64 / search + 1.0)
        * ((hi.y - lo.y) * span as f64 / search + 1.0)
        > MAX_CELLS as f64
    {
        search *= 2.0;
    }
    let grid = Grid::new(&x, lo, hi, search, span);
    let bgrid = Grid::new(bx, lo, hi, search, span);
    let r2 = radius * radius;

    // What the tests read of a candidate, copied in cell order: the candidates of a particle
    // are then three runs of consecutive records instead of gathers from three columns.
    let slots: Vec<Slot> = grid
        .order
        .par_iter()
        .map(|&j| {
            let j = j as usize;
            Slot {
                x: x[j],
                j: j as u32,
                body: part[j].body,
                valid: dmg[j].valid,
            }
        })
        .collect();
    // Each test gets the candidate's squared distance `d2` from row i.
    let same = |i: usize, bi: u16, c: &Slot, d2: f64| {
        c.j as usize > i && c.valid && c.body == bi && d2 < r2
    };
    let other = |bi: u16, c: &Slot, d2: f64| c.valid && c.body != bi && d2 < r2;
    // Repulsion candidates (systems/repulsion.rs): every other particle within the
    // repulsion's range plus the skin, valid or not, so that a failure needs no new lists
    // (the repulsion keeps the pairs with an invalid particle).
    let rd2 = debris_radius * debris_radius;
    let debris = |i: usize, c: &Slot, d2: f64| c.j as usize != i && d2 < rd2;
    let short = debris_radius > 0.0;
    let rc2 = contact_radius * contact_radius;
    let rw2 = wall_radius * wall_radius;
    // One pass over the candidates: each fixed chunk of rows fills its own lists (SPH half
    // list, repulsion candidates, other bodies, boundary particles) with its rows' lengths;
    // then the chunks are copied into place. The lists are those of a count-then-fill build,
    // in the same order, with each candidate tested once instead of twice.
    let mut parts = std::mem::take(&mut nl.build_chunks);
    parts.resize_with(n.div_ceil(BUILD_CHUNK), ChunkLists::default);
    parts.par_iter_mut().enumerate().for_each(|(c, out)| {
        out.clear();
        for i in c * BUILD_CHUNK..((c + 1) * BUILD_CHUNK).min(n) {
            let mut k = [0u32; 4];
            let mut reach = i as u32;
            let mut near = false;
            let bi = part[i].body;
            if dmg[i].valid {
                grid.for_near_slots(x[i], |s| {
                    let cand = &slots[s];
                    let d2 = (x[i] - cand.x).length_squared();
                    if same(i, bi, cand, d2) {
                        out.lists[0].push(cand.j);
                        k[0] += 1;
                        reach = reach.max(cand.j);
                    } else if other(bi, cand, d2) {
                        out.lists[1].push(cand.j);
                        k[1] += 1;
                        near |= d2 < rc2;
                    }
                    if short && debris(i, cand, d2) {
                        out.lists[3].push(cand.j);
                        k[3] += 1;
                    }
                });
            } else {
                grid.for_near_slots(x[i], |s| {
                    let cand = &slots[s];
                    if debris(i, cand, (x[i] - cand.x).length_squared()) {
                        out.lists[3].push(cand.j);
                        k[3] += 1;
                    }
                });
            }
            let mut near_wall = false;
            bgrid.for_near(x[i], |b| {
                let d2 = (x[i] - bx[b]).length_squared();
                if d2 < r2 {
                    out.lists[2].push(b as u32);
                    k[2] += 1;
                    near_wall |= d2 < rw2;
                }
            });
            out.counts.push(k);
            out.reach.push(reach);
            out.near.push(near);
            out.near_wall.push(near_wall);
        }
    });
    let counts: Vec<[u32; 4]> = parts
        .iter()
        .flat_map(|p| p.counts.iter().copied())
        .collect();
    let max = |k: usize| counts.iter().map(|c| c[k]).max().unwrap_or(0) as usize;
    let (cstride, bstride) = (max(1), max(2));
    nl.cstride = cstride;
    nl.bstride = bstride;
    nl.ccount.clear();
    nl.ccount.extend(counts.iter().map(|c| c[1]));
    nl.contact_rows.clear();
    nl.contact_rows.extend(
        parts
            .iter()
            .flat_map(|p| p.near.iter())
            .enumerate()
            .filter(|(_, near)| **near)
            .map(|(i, _)| i as u32),
    );
    nl.bcount.clear();
    nl.bcount.extend(counts.iter().map(|c| c[2]));
    nl.near_wall.clear();
    nl.near_wall
        .extend(parts.iter().flat_map(|p| p.near_wall.iter().copied()));
    compressed_rows(&counts, 0, &mut nl.start, &mut nl.pairs);
    compressed_rows(&counts, 3, &mut nl.dstart, &mut nl.didx);
    // At least one slot per particle, so that the chunked loops below see every particle.
    nl.cidx.resize(n * cstride.max(1), 0);
    nl.bidx.resize(n * bstride.max(1), 0);
    nl.reach.clear();
    nl.reach
        .extend(parts.iter().flat_map(|p| p.reach.iter().copied()));
    // Copy the chunks into place: the compressed lists by their row starts, the strided ones
    // row by row.
    {
        let (start, dstart) = (&nl.start, &nl.dstart);
        let mut pairs_rest = &mut nl.pairs[..];
        let mut didx_rest = &mut nl.didx[..];
        let mut cidx_rest = &mut nl.cidx[..];
        let mut bidx_rest = &mut nl.bidx[..];
        let mut jobs = Vec::with_capacity(parts.len());
        for (c, p) in parts.iter().enumerate() {
            let (lo, hi) = (c * BUILD_CHUNK, ((c + 1) * BUILD_CHUNK).min(n));
            let (a, r) = pairs_rest.split_at_mut((start[hi] - start[lo]) as usize);
            pairs_rest = r;
            let (d, r) = didx_rest.split_at_mut((dstart[hi] - dstart[lo]) as usize);
            didx_rest = r;
            let (cc, r) = cidx_rest.split_at_mut((hi - lo) * cstride);
            cidx_rest = r;
            let (bb, r) = bidx_rest.split_at_mut((hi - lo) * bstride);
            bidx_rest = r;
            jobs.push((p, a, d, cc, bb));
        }
        jobs.into_par_iter().for_each(|(p, a, d, cc, bb)| {
            a.copy_from_slice(&p.lists[0]);
            d.copy_from_slice(&p.lists[3]);
            let (mut oc, mut ob) = (0, 0);
            for (r, k) in p.counts.iter().enumerate() {
                let (kc, kb) = (k[1] as usize, k[2] as usize);
                cc[r * cstride..r * cstride + kc].copy_from_slice(&p.lists[1][oc..oc + kc]);
                bb[r * bstride..r * bstride + kb].copy_from_slice(&p.lists[2][ob..ob + kb]);
                oc += kc;
                ob += kb;
            }
        });
    }
    nl.build_chunks = parts;
    mark_near_debris(nl, dmg);
    nl.x_build = x;
    nl.bx_build = bx.to_vec();
    nl.rebuilds += 1;
    nl.dirty = false;
}

/// `NeighborList::near_debris` from the repulsion candidates: the invalid particles and
/// those with an invalid candidate.
fn mark_near_debris(nl: &mut NeighborList, dmg: &[Damage]) {
    let n = dmg.len();
    let mut near = std::mem::take(&mut nl.near_debris);
    near.clear();
    if nl.dstart.len() == n + 1 && dmg.iter().any(|d| !d.valid) {
        (0..n)
            .into_par_iter()
            .map(|i| !dmg[i].valid || nl.debris(i).iter().any(|&j| !dmg[j as usize].valid))
            .collect_into_vec(&mut near);
    } else {
        near.resize(n, false);
    }
    nl.near_debris = near;
}

/// Rows per chunk of the list build (fixed, so the lists do not depend on the thread count).
const BUILD_CHUNK: usize = 256;

/// One chunk's lists of a build: per list kind (SPH half list, other bodies, boundary
/// particles, repulsion candidates, the order of [`NeighborList`]'s count columns) the rows'
/// entries one after the other, each row's counts and reach. Kept across builds.
#[derive(Clone, Debug, Default)]
pub struct ChunkLists {
    lists: [Vec<u32>; 4],
    counts: Vec<[u32; 4]>,
    reach: Vec<u32>,
    /// The row has another body's particle within body contact's range plus the skin.
    near: Vec<bool>,
    /// The row has a boundary particle within the wall laws' reach plus the skin.
    near_wall: Vec<bool>,
}

impl ChunkLists {
    fn clear(&mut self) {
        for l in &mut self.lists {
            l.clear();
        }
        self.counts.clear();
        self.reach.clear();
        self.near.clear();
        self.near_wall.clear();
    }
}

/// Row starts (`start`, len n + 1) and a zeroed index buffer (`idx`) of a compressed-row list
/// whose row lengths are `counts[i][k]`.
fn compressed_rows(counts: &[[u32; 4]], k: usize, start: &mut Vec<u32>, idx: &mut Vec<u32>) {
    start.clear();
    start.push(0);
    let mut total = 0u32;
    for c in counts {
        total += c[k];
        start.push(total);
    }
    idx.resize(total as usize, 0);
}

/// What a particle brings to the density and strain-rate pair sums, packed in one cache line
/// so that a neighbour costs one gather instead of three components.
///
/// **A failure does not rebuild the lists.** An invalid particle's position here is NaN, so
/// every listed pair with it fails the passes' `r² < (2h)²` test (NaN compares false) and
/// leaves the sums as a list built without it would, at no cost in the pair loops. The
/// repulsion's short lists hold every particle for that reason, and body contact skips
/// invalid candidates (see `docs/decisions/0002-no-list-build-after-a-failure.md`).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub struct PairRec {
    /// Position; NaN for an invalid particle.
    pub x: DVec2,
    /// Velocity.
    pub v: DVec2,
    /// Mass.
    pub m: f64,
    /// Density.
    pub rho: f64,
    /// Volume m/ρ.
    pub vol: f64,
    /// Zero: fills the second group of four f64 ([`PairRec::groups`]).
    pub pad: f64,
}

impl PairRec {
    /// The record as two groups of four f64 (32 bytes each), [`x`, `v`] and [`m`, `rho`,
    /// `vol`, `pad`], for the four-lane loop's loads.
    #[inline(always)]
    pub fn groups(&self) -> &[[f64; 4]; 2] {
        // SAFETY: `repr(C)`, eight f64 in this order and no padding before them (asserted
        // below).
        unsafe { &*(self as *const Self).cast::<[[f64; 4]; 2]>() }
    }
}

const _: () = {
    use std::mem::offset_of;
    assert!(offset_of!(PairRec, v) == 16);
    assert!(offset_of!(PairRec, m) == 32);
    assert!(offset_of!(PairRec, rho) == 40);
    assert!(offset_of!(PairRec, vol) == 48);
    assert!(offset_of!(PairRec, pad) == 56);
};

/// Packs [`PairRec`] of every particle into `out` (reused across steps).
pub fn pack(
    kin: &[Kinematics],
    part: &[Particle],
    den: &[crate::components::Density],
    dmg: &[Damage],
    out: &mut Vec<PairRec>,
) {
    out.resize(kin.len(), PairRec::default());
    out.par_iter_mut().enumerate().for_each(|(i, r)| {
        let (m, rho) = (part[i].mass, den[i].rho);
        *r = PairRec {
            x: if dmg[i].valid { kin[i].x } else { DVec2::NAN },
            v: kin[i].v,
            m,
            rho,
            vol: m / rho,
            pad: 0.0,
        };
    });
}

/// Rows per block of a symmetric pair pass.
pub const BLOCK: usize = 512;

/// A per-particle sum of a pair pass.
pub trait Accum: Copy + Send + Sync {
    /// The empty sum.
    const ZERO: Self;
    /// `self += o`.
    fn add(&mut self, o: &Self);
}

impl<const N: usize> Accum for [f64; N] {
    const ZERO: Self = [0.0; N];
    #[inline(always)]
    fn add(&mut self, o: &Self) {
        for k in 0..N {
            self[k] += o[k];
        }
    }
}

/// Buffers of a symmetric pair pass, kept across steps by the system that owns them.
#[derive(Default)]
pub struct PairScratch<T> {
    /// (first row, end of rows, end of the span written) per block.
    blocks: Vec<(usize, usize, usize)>,
    /// Per-block sums over the block's span.
    bufs: Vec<Vec<T>>,
}

/// Cuts the rows into blocks (see the module doc).
fn blocks<T: Accum>(nl: &NeighborList, n: usize, scr: &mut PairScratch<T>) {
    assert_eq!(
        nl.reach.len(),
        n,
        "neighbour lists are not built for this table"
    );
    scr.blocks.clear();
    let mut lo = 0;
    while lo < n {
        let hi = (lo + BLOCK).min(n);
        let end = nl.reach[lo..hi].iter().copied().max().unwrap_or(0) as usize + 1;
        scr.blocks.push((lo, hi, end.max(hi)));
        lo = hi;
    }
    scr.bufs.resize_with(scr.blocks.len(), Vec::new);
}

/// The block driver of the symmetric pair passes: in parallel over the blocks of
/// [`blocks`], zeroes the block's buffer over its span and calls `row(i, lo, extra, sum_i,
/// buf)` for each of its rows, `buf[j - lo]` being particle `j`'s sum; `extra` is the block's
/// element of `extras` (its slice of an output, or `()`).
fn for_each_block<T, X, R>(scr: &mut PairScratch<T>, extras: Vec<X>, row: R)
where
    T: Accum,
    X: Send,
    R: Fn(usize, usize, &mut X, &mut T, &mut [T]) + Sync,
{
    scr.blocks
        .par_iter()
        .zip(scr.bufs.par_iter_mut())
        .zip(extras)
        .for_each(|((&(lo, hi, end), buf), mut extra)| {
            buf.clear();
            buf.resize(end - lo, T::ZERO);
            for i in lo..hi {
                let mut a = T::ZERO;
                row(i, lo, &mut extra, &mut a, buf);
                buf[i - lo].add(&a);
            }
        });
}

/// Visits every listed same-body pair (i, j > i) once. `pre(i)` gathers what particle `i`
/// brings to all its pairs; `pair(&pre_i, j, p, sum_i, sum_j)` adds the contributions of
/// pair number `p` (its index in `nl.pairs`) to both particles' sums. The sums are read
/// back with [`pair_finish`].
pub fn pair_pass<T, I, P, F>(nl: &NeighborList, n: usize, scr: &mut PairScratch<T>, pre: P, pair: F)
where
    T: Accum,
    P: Fn(usize) -> I + Sync,
    F: Fn(&I, usize, usize, &mut T, &mut T) + Sync,
{
    blocks(nl, n, scr);
    let (start, pairs) = (&nl.start, &nl.pairs);
    let extras = vec![(); scr.blocks.len()];
    for_each_block(scr, extras, |i, lo, _, a, buf| {
        let d = pre(i);
        let (p0, p1) = (start[i] as usize, start[i + 1] as usize);
        for (p, &j) in (p0..p1).zip(&pairs[p0..p1]) {
            let j = j as usize;
            pair(&d, j, p, a, &mut buf[j - lo]);
        }
    });
}

/// [`pair_pass`] over the pairs inside the kernel support, which it also keeps: for each row,
/// `dist2(&pre_i, j)` gives every listed pair's squared distance and the pairs with
/// r² < `r2max` are compacted into the row's slots of `nl.active` (a store and a conditional
/// increment, no branch); then `row(&pre_i, kept, sum_i, buf, lo)` takes the row's kept
/// pairs at once (for the row driver, [`crate::systems::lanes::row`], which takes them
/// several at a time): `kept` holds them with r² in `w`, to be replaced by W and (dW/dr)/r
/// and stored for [`pair_pass_active_rows`] (row `i` from `start[i]`, `active_count[i]`
/// entries, in list order), and particle `j`'s sum is `buf[j - lo]`.
///
/// The momentum pass then visits only the pairs inside the support (73–80 % of the list; the
/// rest is the skin), in the same order, with no distance branch. Each row is compacted first
/// and then computed, rather than testing each pair's distance in the arithmetic loop: once
/// the lattice is sheared, which listed pairs are in the skin is as good as random and that
/// branch mispredicts. See `docs/decisions/0003-pair-passes-keep-the-pairs-inside-the-support.md`.
///
/// Each row's kept pairs are handed over at once, for loops that take them several at a
/// time: `row(&pre_i, kept, sum_i, buf, lo)`, where `kept` holds the row's pairs inside the
/// support with r² in `w`, to be replaced by W and (dW/dr)/r, and particle `j`'s sum is
/// `buf[j - lo]`.
pub fn pair_pass_compact_rows<T, I, P, D, F>(
    nl: &mut NeighborList,
    n: usize,
    scr: &mut PairScratch<T>,
    pre: P,
    r2max: f64,
    dist2: D,
    row: F,
) where
    T: Accum,
    P: Fn(usize) -> I + Sync,
    D: Fn(&I, usize) -> f64 + Sync,
    F: Fn(&I, &mut [ActivePair], &mut T, &mut [T], usize) + Sync,
{
    blocks(nl, n, scr);
    let (start, pairs) = (&nl.start, &nl.pairs);
    nl.active.resize(pairs.len(), ActivePair::default());
    nl.active_count.resize(n, 0);
    let mut chunks = Vec::with_capacity(scr.blocks.len());
    let (mut rest, mut crest) = (&mut nl.active[..], &mut nl.active_count[..]);
    for &(lo, hi, _) in &scr.blocks {
        let (c, r) = rest.split_at_mut((start[hi] - start[lo]) as usize);
        let (cc, cr) = crest.split_at_mut(hi - lo);
        chunks.push((c, cc));
        rest = r;
        crest = cr;
    }
    for_each_block(scr, chunks, |i, lo, (out, count), a, buf| {
        let d = pre(i);
        let base = start[lo] as usize;
        let (p0, p1) = (start[i] as usize, start[i + 1] as usize);
        let kept = &mut out[p0 - base..p1 - base];
        // Compaction: k ≤ the pairs visited before this one < kept.len(); a pair outside
        // the support is overwritten by the next one or left past the count. r² waits in w.
        let mut k = 0;
        for &j in &pairs[p0..p1] {
            let r2 = dist2(&d, j as usize);
            kept[k] = ActivePair { w: r2, f: 0.0, j };
            k += (r2 < r2max) as usize;
        }
        count[i - lo] = k as u32;
        row(&d, &mut kept[..k], a, buf, lo);
    });
    nl.active_fresh = true;
}

/// Visits the pairs that the last [`pair_pass_compact_rows`] found inside the support, each
/// once, a row at a time: `row(&pre_i, kept, sum_i, buf, lo)` with the row's kept pairs and
/// their W and (dW/dr)/r, particle `j`'s sum being `buf[j - lo]`.
pub fn pair_pass_active_rows<T, I, P, F>(
    nl: &NeighborList,
    n: usize,
    scr: &mut PairScratch<T>,
    pre: P,
    row: F,
) where
    T: Accum,
    P: Fn(usize) -> I + Sync,
    F: Fn(&I, &[ActivePair], &mut T, &mut [T], usize) + Sync,
{
    assert!(
        nl.active_fresh && nl.active_count.len() == n,
        "the pairs inside the support are not found for this step"
    );
    blocks(nl, n, scr);
    let (start, active, count) = (&nl.start, &nl.active, &nl.active_count);
    let extras = vec![(); scr.blocks.len()];
    for_each_block(scr, extras, |i, lo, _, a, buf| {
        let d = pre(i);
        let p0 = start[i] as usize;
        row(&d, &active[p0..p0 + count[i] as usize], a, buf, lo);
    });
}

/// Hands every particle's total of the last [`pair_pass`] to `finish(i, total, a_i, b_i)`,
/// in parallel over two columns `a` and `b` (one element per particle each; taken as two
/// slices, so no per-step vector of element pairs is built).
pub fn pair_finish<T, A, B, F>(scr: &PairScratch<T>, a: &mut [A], b: &mut [B], finish: F)
where
    T: Accum,
    A: Send,
    B: Send,
    F: Fn(usize, T, &mut A, &mut B) + Sync,
{
    let mut chunks = Vec::with_capacity(scr.blocks.len());
    let (mut ra, mut rb) = (a, b);
    for &(lo, hi, _) in &scr.blocks {
        let (ca, na) = ra.split_at_mut(hi - lo);
        let (cb, nb) = rb.split_at_mut(hi - lo);
        chunks.push((lo, ca, cb));
        ra = na;
        rb = nb;
    }
    let (blocks, bufs) = (&scr.blocks, &scr.bufs);
    chunks
        .into_par_iter()
        .enumerate()
        .for_each(|(c, (lo, ca, cb))| {
            // Earlier blocks whose span reaches into this one.
            let spill: Vec<usize> = (0..c).filter(|&b| blocks[b].2 > lo).collect();
            for (k, (oa, ob)) in ca.iter_mut().zip(cb.iter_mut()).enumerate() {
                let i = lo + k;
                let mut t = bufs[c][k];
                for &b in &spill {
                    let (blo, _, bend) = blocks[b];
                    if i < bend {
                        t.add(&bufs[b][i - blo]);
                    }
                }
                finish(i, t, oa, ob);
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_finds_all_points_within_radius() {
        let pts: Vec<DVec2> = (0..400)
            .map(|i| {
                DVec2::new(
                    (i % 20) as f64 * 0.1 + 0.013 * (i as f64).sin(),
                    (i / 20) as f64 * 0.1,
                )
            })
            .collect();
        let (lo, hi) = bounds(&pts, &[]);
        for span in [1, 2, 3] {
            let g = Grid::new(&pts, lo, hi, 0.31, span);
            for (i, p) in pts.iter().enumerate() {
                let mut found = vec![];
                g.for_near(*p, |j| {
                    if (pts[j] - *p).length() < 0.31 {
                        found.push(j)
                    }
                });
                let brute: Vec<usize> = (0..pts.len())
                    .filter(|&j| (pts[j] - *p).length() < 0.31)
                    .collect();
                found.sort();
                assert_eq!(found, brute, "point {i}, span {span}");
            }
        }
    }
}
