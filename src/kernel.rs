//! The cubic-spline (M4) kernel in 2D, support 2h, normalisation 10/(7πh²).
//!
//! Each piece of the spline (W and dW/dr inside and outside q = 1, and (dW/dr)/r inside) is
//! written once, generic over the lane type ([`crate::lanes::Lane`]), and every evaluation
//! is put together from them: the scalar ones for one pair, [`CubicSpline::w_and_f`] and
//! [`CubicSpline::w_f_and_inv`] for one, two or four pairs at a time, each lane with the
//! scalar values to the bit.
//!
//! Reference: J.J. Monaghan, "Smoothed particle hydrodynamics", Rep. Prog. Phys. 68 (2005) 1703.

use crate::lanes::Lane;
use glam::DVec2;

/// Cubic-spline kernel with smoothing length h.
#[derive(Clone, Copy, Debug)]
pub struct CubicSpline {
    /// Smoothing length h, m.
    pub h: f64,
    inv_h: f64,
    sigma: f64,
}

impl CubicSpline {
    /// Kernel of smoothing length `h` (2D).
    pub fn new(h: f64) -> Self {
        Self {
            h,
            inv_h: 1.0 / h,
            sigma: 10.0 / (7.0 * std::f64::consts::PI * h * h),
        }
    }

    /// Support radius 2h.
    pub fn support(&self) -> f64 {
        2.0 * self.h
    }

    /// W(r).
    #[inline(always)]
    pub fn w(&self, r: f64) -> f64 {
        let q = r * self.inv_h;
        if q < 1.0 {
            self.w_inner(q)
        } else if q < 2.0 {
            self.w_outer(2.0 - q)
        } else {
            0.0
        }
    }

    /// dW/dr.
    #[inline(always)]
    pub fn dw_dr(&self, r: f64) -> f64 {
        let q = r * self.inv_h;
        if q < 1.0 {
            self.dw_inner(q)
        } else if q < 2.0 {
            self.dw_outer(2.0 - q)
        } else {
            0.0
        }
    }

    /// W and ∇ᵢW for xᵢⱼ = xᵢ − xⱼ in one evaluation: zero beyond the support without a square
    /// root, and one branch on q for both.
    #[inline(always)]
    pub fn w_and_grad(&self, xij: DVec2) -> (f64, DVec2) {
        let r2 = xij.length_squared();
        let h2 = self.h * self.h;
        if r2 >= 4.0 * h2 || r2 == 0.0 {
            return (if r2 == 0.0 { self.sigma } else { 0.0 }, DVec2::ZERO);
        }
        let r = r2.sqrt();
        let q = r * self.inv_h;
        let (w, dw) = if q < 1.0 {
            (self.w_inner(q), self.dw_inner(q))
        } else {
            let t = 2.0 - q;
            (self.w_outer(t), self.dw_outer(t))
        };
        (w, xij * (dw / r))
    }

    /// W and (dW/dr)/r for pairs at squared distance `r2` inside the support
    /// (0 < r2 < 4h², the caller's test), one pair per lane of `L`: ∇ᵢWᵢⱼ = xᵢⱼ·(dW/dr)/r.
    /// The pair loops evaluate the kernel on the fly with this, which costs less than storing
    /// and re-reading W and ∇W for every listed pair. `f64` takes the pair's piece of the
    /// spline; the lanes compute both and select, so each lane holds `f64`'s values to the
    /// bit.
    #[inline(always)]
    pub fn w_and_f<L: Lane>(&self, r2: L) -> (L, L) {
        let r = r2.sqrt();
        let q = r * L::splat(self.inv_h);
        L::either(
            q.lt(L::splat(1.0)),
            #[inline(always)]
            || (self.w_inner(q), self.f_inner(q)),
            #[inline(always)]
            || {
                let t = L::splat(2.0) - q;
                (self.w_outer(t), self.dw_outer(t) / r)
            },
        )
    }

    /// W, (dW/dr)/r and 1/(r² + e2) for pairs at squared distance `r2` inside the support
    /// (0 ≤ r2 < 4h²), one pair per lane of `L`, with one division per pair: the outer
    /// piece's 1/r and 1/(r² + e2) both come from 1/(r(r² + e2)). The density pass's
    /// diffusion term needs the second. The values differ from [`Self::w_and_f`]'s and a
    /// division's in the last bits only.
    #[inline(always)]
    pub fn w_f_and_inv<L: Lane>(&self, r2: L, e2: f64) -> (L, L, L) {
        let r = r2.sqrt();
        let q = r * L::splat(self.inv_h);
        let d = r2 + L::splat(e2);
        let inner = q.lt(L::splat(1.0));
        // Inner piece: 1/d; outer piece: 1/(r d), from one division.
        let inv = L::splat(1.0)
            / L::either(
                inner,
                #[inline(always)]
                || d,
                #[inline(always)]
                || r * d,
            );
        let (w, f) = L::either(
            inner,
            #[inline(always)]
            || (self.w_inner(q), self.f_inner(q)),
            #[inline(always)]
            || {
                let t = L::splat(2.0) - q;
                (self.w_outer(t), self.dw_outer(t) * (d * inv))
            },
        );
        (
            w,
            f,
            L::either(
                inner,
                #[inline(always)]
                || inv,
                #[inline(always)]
                || r * inv,
            ),
        )
    }

    /// Squared support radius 4h².
    #[inline(always)]
    pub fn support2(&self) -> f64 {
        4.0 * self.h * self.h
    }

    /// ∇ᵢWᵢⱼ for xᵢⱼ = xᵢ − xⱼ (zero at r = 0).
    #[inline(always)]
    pub fn grad(&self, xij: DVec2) -> DVec2 {
        let r = xij.length();
        if r <= 1e-12 * self.h {
            return DVec2::ZERO;
        }
        xij * (self.dw_dr(r) / r)
    }

    // The spline's pieces, each written once and used by every evaluation above, in every
    // lane width: q = r/h, t = 2 − q, s = σ/h.

    /// W for q < 1: σ(1 − 1.5q² + 0.75q³).
    #[inline(always)]
    fn w_inner<L: Lane>(&self, q: L) -> L {
        let c = L::splat;
        c(self.sigma) * (c(1.0) - c(1.5) * q * q + c(0.75) * q * q * q)
    }

    /// W for 1 ≤ q < 2: σt³/4.
    #[inline(always)]
    fn w_outer<L: Lane>(&self, t: L) -> L {
        L::splat(self.sigma * 0.25) * t * t * t
    }

    /// dW/dr for q < 1: s(−3q + 2.25q²).
    #[inline(always)]
    fn dw_inner<L: Lane>(&self, q: L) -> L {
        let c = L::splat;
        c(self.sigma * self.inv_h) * (c(-3.0) * q + c(2.25) * q * q)
    }

    /// (dW/dr)/r for q < 1, without a division: s(−3 + 2.25q)/h.
    #[inline(always)]
    fn f_inner<L: Lane>(&self, q: L) -> L {
        let c = L::splat;
        c(self.sigma * self.inv_h) * (c(-3.0) + c(2.25) * q) * c(self.inv_h)
    }

    /// dW/dr for 1 ≤ q < 2: −0.75 s t².
    #[inline(always)]
    fn dw_outer<L: Lane>(&self, t: L) -> L {
        L::splat(-(self.sigma * self.inv_h) * 0.75) * t * t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lane kernel of width `L` gives each lane the scalar function's values to the bit,
    /// over the support (both pieces, the piece boundary q = 1, r = 0) and for lanes of
    /// either piece.
    fn lanes_equal_the_scalar_kernel<L: Lane>(lanes: impl Fn(L) -> Vec<f64>) {
        let k = CubicSpline::new(0.375e-3);
        let e2 = 0.01 * k.h * k.h;
        let n = 4_001;
        let r2s: Vec<f64> = (0..n)
            .map(|i| k.support2() * i as f64 / n as f64)
            .chain([
                k.h * k.h,
                k.h * k.h * (1.0 - 1e-15),
                k.h * k.h * (1.0 + 1e-15),
            ])
            .collect();
        let m = r2s.len();
        for a in 0..m {
            // Lanes from both ends and the middle of the range: mixed pieces.
            let r = [
                r2s[a],
                r2s[m - 1 - a],
                r2s[(a + m / 2) % m],
                r2s[(a * 7) % m],
            ];
            let v = L::from_fn(|l| r[l]);
            let (w, f, inv) = k.w_f_and_inv(v, e2);
            let (w2, f2) = k.w_and_f(v);
            let (w, f, inv, w2, f2) = (lanes(w), lanes(f), lanes(inv), lanes(w2), lanes(f2));
            for (l, &r2) in r.iter().take(L::N).enumerate() {
                let (sw, sf, sinv) = k.w_f_and_inv(r2, e2);
                assert_eq!(w[l].to_bits(), sw.to_bits(), "W at r² = {r2}");
                assert_eq!(f[l].to_bits(), sf.to_bits(), "f at r² = {r2}");
                assert_eq!(inv[l].to_bits(), sinv.to_bits(), "1/d at r² = {r2}");
                let (sw, sf) = k.w_and_f(r2);
                assert_eq!(w2[l].to_bits(), sw.to_bits(), "W at r² = {r2}");
                if r2 > 0.0 {
                    assert_eq!(f2[l].to_bits(), sf.to_bits(), "f at r² = {r2}");
                }
            }
        }
    }

    /// Two SSE2 lanes: each lane holds the scalar kernel's values to the bit.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn two_lane_kernel_equals_the_scalar_kernel_bit_for_bit() {
        lanes_equal_the_scalar_kernel::<crate::lanes::F64x2>(|v| v.to_array().to_vec());
    }

    /// Four AVX lanes, the same (skipped where the processor has no AVX).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn four_lane_kernel_equals_the_scalar_kernel_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx") {
            eprintln!("no AVX on this processor: nothing to check");
            return;
        }
        lanes_equal_the_scalar_kernel::<crate::lanes::F64x4>(|v| v.to_array().to_vec());
    }

    /// The spline's pieces as the scalar functions use them, against the closed forms of
    /// W and dW/dr written out (the form before the pieces were shared), to the bit.
    #[test]
    fn pieces_are_the_closed_forms() {
        let k = CubicSpline::new(0.3);
        let (sigma, inv_h) = (k.sigma, k.inv_h);
        let s = sigma * inv_h;
        for i in 0..2_000 {
            let r = k.support() * i as f64 / 2_000.0;
            let q = r * inv_h;
            let (w, dw) = if q < 1.0 {
                (
                    sigma * (1.0 - 1.5 * q * q + 0.75 * q * q * q),
                    s * (-3.0 * q + 2.25 * q * q),
                )
            } else {
                let t = 2.0 - q;
                (sigma * 0.25 * t * t * t, -s * 0.75 * t * t)
            };
            assert_eq!(k.w(r).to_bits(), w.to_bits(), "W at r = {r}");
            assert_eq!(k.dw_dr(r).to_bits(), dw.to_bits(), "dW/dr at r = {r}");
            if r > 0.0 {
                let (wf, f) = k.w_and_f(r * r);
                let f_closed = if q < 1.0 {
                    s * (-3.0 + 2.25 * q) * inv_h
                } else {
                    let t = 2.0 - q;
                    -s * 0.75 * t * t / (r * r).sqrt()
                };
                let q2 = (r * r).sqrt() * inv_h;
                if (q2 < 1.0) == (q < 1.0) {
                    let w2 = if q2 < 1.0 {
                        sigma * (1.0 - 1.5 * q2 * q2 + 0.75 * q2 * q2 * q2)
                    } else {
                        let t = 2.0 - q2;
                        sigma * 0.25 * t * t * t
                    };
                    assert_eq!(wf.to_bits(), w2.to_bits(), "W(r²) at r = {r}");
                    if q2 == q {
                        assert_eq!(f.to_bits(), f_closed.to_bits(), "f at r = {r}");
                    }
                }
            }
        }
    }

    /// Σⱼ Vⱼ Wᵢⱼ = 1 on a full lattice (kernel normalisation), to 1 %: at h = 1.5 dx the M4
    /// kernel's lattice sum is 1.0034 (quadrature error), while a wrong normalisation constant
    /// (1D/3D ones, or 1/(πh²)) is off by more than 25 %.
    #[test]
    fn kernel_partition_of_unity_on_lattice() {
        let dx = 0.1;
        let k = CubicSpline::new(1.5 * dx);
        let mut sum = 0.0;
        for i in -6..=6 {
            for j in -6..=6 {
                let r = DVec2::new(i as f64 * dx, j as f64 * dx).length();
                sum += dx * dx * k.w(r);
            }
        }
        assert!((sum - 1.0).abs() < 1e-2, "Σ V W = {sum}");
    }

    /// The continuous integral ∫W dA = 1 (radial quadrature), to 1e-6.
    #[test]
    fn kernel_integrates_to_one() {
        let k = CubicSpline::new(0.7);
        let n = 20000;
        let dr = k.support() / n as f64;
        let s: f64 = (0..n)
            .map(|i| {
                let r = (i as f64 + 0.5) * dr;
                2.0 * std::f64::consts::PI * r * k.w(r) * dr
            })
            .sum();
        assert!((s - 1.0).abs() < 1e-6, "∫W = {s}");
    }

    /// −Σⱼ Vⱼ (fᵢ − fⱼ) ∇ᵢW reproduces the gradient of a linear field on a full lattice, to
    /// 1 % (measured 0.7 % at h = 1.5 dx: the lattice sum −Σ V x⊗∇W is 1.0067 I), with the
    /// right sign and direction.
    #[test]
    fn linear_field_gradient_on_lattice() {
        let dx = 0.01;
        let k = CubicSpline::new(1.5 * dx);
        let g = DVec2::new(3.0, -2.0);
        let f = |x: DVec2| 1.0 + g.dot(x);
        let xi = DVec2::new(0.0123, -0.004);
        let mut grad = DVec2::ZERO;
        for i in -6..=6 {
            for j in -6..=6 {
                let xj = xi + DVec2::new(i as f64 * dx, j as f64 * dx);
                let xij = xi - xj;
                grad -= dx * dx * (f(xi) - f(xj)) * k.grad(xij);
            }
        }
        assert!((grad - g).length() / g.length() < 1e-2, "grad = {grad}");
    }

    /// The fused evaluation agrees with `w` and `grad` to round-off, inside and beyond support.
    #[test]
    fn fused_evaluation_matches() {
        let k = CubicSpline::new(0.3);
        for &(x, y) in &[
            (0.01, 0.02),
            (0.2, -0.1),
            (0.35, 0.3),
            (0.59, 0.0),
            (0.7, 0.1),
        ] {
            let v = DVec2::new(x, y);
            let (w, g) = k.w_and_grad(v);
            assert!((w - k.w(v.length())).abs() < 1e-12 * k.w(0.0));
            assert!((g - k.grad(v)).length() < 1e-12 * (1.0 + k.grad(v).length()));
        }
    }

    /// The on-the-fly form (W, (dW/dr)/r) agrees with `w` and `grad` inside the support.
    #[test]
    fn w_and_f_matches() {
        let k = CubicSpline::new(0.3);
        for &(x, y) in &[
            (0.001, 0.0),
            (0.01, 0.02),
            (0.2, -0.1),
            (0.35, 0.3),
            (0.59, 0.0),
        ] {
            let v = DVec2::new(x, y);
            let (w, f) = k.w_and_f(v.length_squared());
            assert!((w - k.w(v.length())).abs() < 1e-12 * k.w(0.0));
            assert!((v * f - k.grad(v)).length() < 1e-12 * (1.0 + k.grad(v).length()));
        }
    }

    /// dW/dr is the derivative of W (central differences, 1e-6 relative).
    #[test]
    fn derivative_matches_finite_difference() {
        let k = CubicSpline::new(1.0);
        for &r in &[0.1, 0.5, 0.99, 1.01, 1.5, 1.9] {
            let e = 1e-6;
            let fd = (k.w(r + e) - k.w(r - e)) / (2.0 * e);
            assert!((fd - k.dw_dr(r)).abs() < 1e-6 * k.dw_dr(r).abs().max(1.0));
        }
    }
}
