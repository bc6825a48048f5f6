//! The pair sums in SSE2 lanes (`numerics.simd`, the default on x86-64): a run agrees with the
//! scalar loops' run to round-off, particle by particle, with and without the density
//! diffusion (the two forms of the density pass's lanes) and the artificial stress (the two
//! forms of the momentum pass's). The kernel values themselves are
//! the scalar ones to the bit (`kernel::tests`). Four lanes (AVX2, `numerics.avx2`) give the
//! two lanes' run to the bit, and so do the four-lane loops compiled for AVX-512VL
//! (`numerics.avx512`).

mod common;

use ecap_ecs::Simulation;
use ecap_ecs::resources::SimConfig;

fn segal(simd: &str, diffusion: &str, art_eps: &str) -> Simulation {
    segal_lanes(simd, "true", "true", diffusion, art_eps)
}

fn segal_lanes(simd: &str, avx2: &str, avx512: &str, diffusion: &str, art_eps: &str) -> Simulation {
    let ls = common::load(
        "verification/segal.ron",
        &[
            ("numerics.dx", "0.001"),
            ("numerics.density_diffusion", diffusion),
            ("numerics.art_stress_eps", art_eps),
            ("numerics.simd", simd),
            ("numerics.avx2", avx2),
            ("numerics.avx512", avx512),
        ],
    );
    Simulation::new(ls)
}

/// Segal at dx = 1 mm (500 particles), 6,000 steps (into the punch's ramp, the billet
/// compressed against the die), lanes against scalar loops: every particle's position within
/// 1e-9 dx and velocity within 1e-9 of the largest speed. The lanes change only the order in
/// which a row's own sum is added, so the runs differ in the last bits and no more; on
/// x86-64 they must differ (the lanes ran).
fn lanes_agree_with_scalar(diffusion: &str, art_eps: &str) {
    let steps = 6_000;
    let mut a = segal("false", diffusion, art_eps);
    let mut b = segal("true", diffusion, art_eps);
    assert!(!a.world.resource::<SimConfig>().simd);
    assert_eq!(
        b.world.resource::<SimConfig>().simd,
        cfg!(target_arch = "x86_64")
    );
    for _ in 0..steps {
        a.step().unwrap();
        b.step().unwrap();
    }
    let (vmax, dxmax, dvmax) = common::state_difference(&a.state(), &b.state());
    let dx = 0.001;
    assert!(vmax > 1.0, "nothing moved: |v|max = {vmax}");
    eprintln!(
        "δ = {diffusion}, ε = {art_eps}: max |Δx| {dxmax:.2e} m, max |Δv| {dvmax:.2e} of {vmax:.3} m/s"
    );
    assert!(dxmax < 1e-9 * dx, "positions differ by {dxmax} m");
    assert!(
        dvmax < 1e-9 * vmax,
        "velocities differ by {dvmax} of {vmax} m/s"
    );
    if cfg!(target_arch = "x86_64") {
        assert!(dvmax > 0.0, "the lanes' run is the scalar run to the bit");
    }
}

/// The shipped segal numerics: no diffusion, artificial stress on.
#[test]
fn lanes_agree_with_scalar_loops_without_diffusion() {
    lanes_agree_with_scalar("0", "0.3");
}

/// The damage scenes' diffusion (δ = 0.1), and the momentum lanes without artificial stress.
#[test]
fn lanes_agree_with_scalar_loops_with_diffusion_without_artificial_stress() {
    lanes_agree_with_scalar("0.1", "0");
}

/// Segal at dx = 1 mm, 4,000 steps (into the ramp), two lanes against the lanes that
/// `numerics.avx2` = `avx2` and `numerics.avx512` = `avx512` select: every position and
/// velocity the same to the bit, with and without the diffusion and the artificial stress
/// (the four forms of the two passes' lanes). `on` reads whether the wider setting took
/// effect, which it must exactly where the processor `has` the features; without them the
/// setting falls back and there is nothing to compare.
fn wider_lanes_give_the_two_lanes_run(
    avx2: &str,
    avx512: &str,
    has: bool,
    on: fn(&SimConfig) -> bool,
) {
    for (diffusion, art_eps) in [("0", "0.3"), ("0.1", "0")] {
        let mut a = segal_lanes("true", "false", "false", diffusion, art_eps);
        let mut b = segal_lanes("true", avx2, avx512, diffusion, art_eps);
        assert!(!on(a.world.resource::<SimConfig>()));
        assert_eq!(on(b.world.resource::<SimConfig>()), has);
        if !has {
            eprintln!("the processor lacks the features: nothing to compare");
            return;
        }
        for _ in 0..4_000 {
            a.step().unwrap();
            b.step().unwrap();
        }
        let (vmax, dxmax, dvmax) = common::state_difference(&a.state(), &b.state());
        assert!(vmax > 1.0, "nothing moved: |v|max = {vmax}");
        assert_eq!(
            dxmax, 0.0,
            "δ = {diffusion}, ε = {art_eps}: positions differ"
        );
        assert_eq!(
            dvmax, 0.0,
            "δ = {diffusion}, ε = {art_eps}: velocities differ"
        );
    }
}

/// Four lanes (AVX2) against two, to the bit.
#[test]
fn four_lanes_give_the_two_lanes_run_to_the_bit() {
    #[cfg(target_arch = "x86_64")]
    let has = std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    let has = false;
    wider_lanes_give_the_two_lanes_run("true", "false", has, |c| c.avx2);
}

/// The four-lane loops compiled for AVX-512VL against two lanes, to the bit.
#[test]
fn avx512_build_of_four_lanes_gives_the_two_lanes_run_to_the_bit() {
    #[cfg(target_arch = "x86_64")]
    let has = std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512vl");
    #[cfg(not(target_arch = "x86_64"))]
    let has = false;
    wider_lanes_give_the_two_lanes_run("true", "true", has, |c| c.avx512);
}
