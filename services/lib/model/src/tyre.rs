//! Tyre–runway friction: the Pacejka "magic formula" of eq. (3).
//!
//! ```text
//! μ(λ; θ) = θ1 · sin(θ2 · atan(θ3 · λ))                                  (3)
//! dμ/dλ   = θ1 · θ2 · θ3 · cos(θ2 · atan(θ3 λ)) / (1 + (θ3 λ)²)
//! ```
//!
//! The paper's three surfaces (section II.C):
//!
//! | surface | θ1  | θ2     | θ3        |
//! |---------|-----|--------|-----------|
//! | dry     | 0.8 | 1.5344 | 14.0326   |
//! | wet     | 0.4 | 2.0192 | 8.2098    |
//! | ice     | 0.2 | 2.0875 | 7.201788  |
//!
//! **Optimal slip (OPS) and peak friction** are computed from the curve, not typed in:
//! for `θ2 > 1` the curve has its single maximum where `θ2 · atan(θ3 λ) = π/2`, so
//!
//! ```text
//! λ_opt = tan(π / (2 θ2)) / θ3,      μ_max = μ(λ_opt) = θ1.
//! ```
//!
//! This gives λ_opt = 0.1170 (dry), 0.1200 (wet), 0.1300 (ice) to four decimals, and a locked
//! wheel (λ = 1) keeps μ(1) = 0.596 (dry), 0.085 (wet), 0.030 (ice). A unit test checks the closed
//! form against a direct numerical maximisation of the curve. A curve with `θ2 ≤ 1` rises all
//! the way to λ = 1 (no peak inside the slip range) and is rejected by [`Pacejka::new`], as is
//! one whose peak lies beyond λ = 1, and one whose friction turns negative before λ = 1: the sine
//! falls below zero once `θ2 · atan(θ3 λ) > π`, from `λ₀ = tan(π / θ2) / θ3` on (possible only
//! for `θ2 > 2`), so a curve is physical on [0, 1] exactly when `θ2 · atan(θ3) ≤ π`. That
//! condition also makes the peak the only one there (the sine rises on [0, π/2] and falls on
//! [π/2, π]). The paper's curves have `θ2 · atan(θ3)` = 2.301 (dry), 2.927 (wet), 2.991 (ice).
//!
//! The formula is odd in λ: negative slip (wheel faster than the ground) gives a driving force.

use core::f64::consts::FRAC_PI_2;
use std::fmt;

/// The three Pacejka coefficients `θ1, θ2, θ3` of eq. (3).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pacejka {
    /// Peak friction coefficient θ1 (dimensionless).
    pub theta1: f64,
    /// Shape factor θ2 (dimensionless, > 1 for a curve with a peak).
    pub theta2: f64,
    /// Stiffness factor θ3 (dimensionless).
    pub theta3: f64,
}

/// Why a set of Pacejka coefficients is not a usable friction curve.
#[derive(Clone, Debug, PartialEq)]
pub enum PacejkaError {
    /// A coefficient is NaN, infinite or not strictly positive.
    NotPositive { coefficient: &'static str, value: f64 },
    /// `θ2 ≤ 1`: the curve has no maximum, so no optimal slip exists.
    NoPeak { theta2: f64 },
    /// The maximum lies beyond slip 1 (a locked wheel), outside the physical range.
    PeakBeyondLock { optimal_slip: f64 },
    /// `θ2 · atan(θ3) > π`: friction turns negative at `slip < 1` (a wheel past it is pushed
    /// forward by the runway).
    NegativeBeforeLock { theta2: f64, theta3: f64, slip: f64 },
}

impl fmt::Display for PacejkaError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NotPositive { coefficient, value } => {
                write!(f, "{coefficient} = {value}: must be finite and > 0")
            }
            Self::NoPeak { theta2 } => {
                write!(f, "theta2 = {theta2}: must be > 1 so that the friction curve has a peak (an optimal slip)")
            }
            Self::PeakBeyondLock { optimal_slip } => {
                write!(f, "the curve's peak is at slip {optimal_slip}: it must lie in (0, 1]; increase theta3")
            }
            Self::NegativeBeforeLock { theta2, theta3, slip } => write!(
                f,
                "theta2 = {theta2} with theta3 = {theta3}: friction theta1*sin(theta2*atan(theta3*slip)) turns \
                 negative at slip {slip:.4}, before a locked wheel (slip 1); theta2*atan(theta3) must be <= pi"
            ),
        }
    }
}

impl std::error::Error for PacejkaError {}

impl Pacejka {
    /// The paper's dry runway.
    pub const DRY: Self = Self { theta1: 0.8, theta2: 1.5344, theta3: 14.0326 };
    /// The paper's wet runway.
    pub const WET: Self = Self { theta1: 0.4, theta2: 2.0192, theta3: 8.2098 };
    /// The paper's ice runway.
    pub const ICE: Self = Self { theta1: 0.2, theta2: 2.0875, theta3: 7.201788 };

    /// Checked constructor: every coefficient finite and positive, a peak inside (0, 1].
    pub fn new(theta1: f64, theta2: f64, theta3: f64) -> Result<Self, PacejkaError> {
        for (coefficient, value) in [("theta1", theta1), ("theta2", theta2), ("theta3", theta3)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(PacejkaError::NotPositive { coefficient, value });
            }
        }
        if theta2 <= 1.0 {
            return Err(PacejkaError::NoPeak { theta2 });
        }
        let p = Self { theta1, theta2, theta3 };
        let optimal_slip = p.optimal_slip();
        if !(optimal_slip > 0.0 && optimal_slip <= 1.0) {
            return Err(PacejkaError::PeakBeyondLock { optimal_slip });
        }
        if theta2 * theta3.atan() > std::f64::consts::PI {
            let slip = (std::f64::consts::PI / theta2).tan() / theta3;
            return Err(PacejkaError::NegativeBeforeLock { theta2, theta3, slip });
        }
        Ok(p)
    }

    /// Friction coefficient μ(λ), eq. (3).
    #[inline]
    pub fn mu(&self, slip: f64) -> f64 {
        self.theta1 * (self.theta2 * (self.theta3 * slip).atan()).sin()
    }

    /// Slope dμ/dλ of eq. (3).
    #[inline]
    pub fn dmu(&self, slip: f64) -> f64 {
        let z = self.theta3 * slip;
        self.theta1 * self.theta2 * self.theta3 * (self.theta2 * z.atan()).cos() / (1.0 + z * z)
    }

    /// μ(λ) and dμ/dλ together (one `atan`).
    #[inline]
    pub fn mu_and_slope(&self, slip: f64) -> (f64, f64) {
        let z = self.theta3 * slip;
        let (s, c) = (self.theta2 * z.atan()).sin_cos();
        (self.theta1 * s, self.theta1 * self.theta2 * self.theta3 * c / (1.0 + z * z))
    }

    /// Optimal slip λ_opt: the argmax of the curve, `tan(π/(2θ2)) / θ3`.
    pub fn optimal_slip(&self) -> f64 {
        (FRAC_PI_2 / self.theta2).tan() / self.theta3
    }

    /// Peak friction μ(λ_opt) (equal to θ1 for a curve with a peak).
    pub fn peak_mu(&self) -> f64 {
        self.mu(self.optimal_slip())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Golden-section maximisation of μ on [0, 1]: an independent reference for the closed form.
    fn numeric_peak(p: &Pacejka) -> (f64, f64) {
        let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
        let g = (5.0_f64.sqrt() - 1.0) / 2.0;
        for _ in 0..200 {
            let a = hi - g * (hi - lo);
            let b = lo + g * (hi - lo);
            if p.mu(a) < p.mu(b) { lo = a } else { hi = b }
        }
        let x = 0.5 * (lo + hi);
        (x, p.mu(x))
    }

    #[test]
    fn closed_form_peak_matches_numerical_maximum() {
        for (p, ops_expected) in [(Pacejka::DRY, 0.1170), (Pacejka::WET, 0.1200), (Pacejka::ICE, 0.1300)] {
            let (x, m) = numeric_peak(&p);
            assert!((p.optimal_slip() - x).abs() < 1e-7, "ops {} vs numeric {x}", p.optimal_slip());
            assert!((p.peak_mu() - m).abs() < 1e-12);
            assert!((p.peak_mu() - p.theta1).abs() < 1e-12);
            // the values quoted in the module docs, to 4 decimals
            assert!((p.optimal_slip() - ops_expected).abs() < 5e-5, "{p:?}: {}", p.optimal_slip());
            assert!(p.dmu(p.optimal_slip()).abs() < 1e-9);
        }
    }

    #[test]
    fn slope_matches_finite_difference() {
        for p in [Pacejka::DRY, Pacejka::WET, Pacejka::ICE] {
            for i in -10..=100 {
                let l = i as f64 / 100.0;
                let h = 1e-6;
                let fd = (p.mu(l + h) - p.mu(l - h)) / (2.0 * h);
                let (m, s) = p.mu_and_slope(l);
                assert!((s - fd).abs() < 1e-6, "slip {l}: {s} vs {fd}");
                assert!((s - p.dmu(l)).abs() < 1e-12 && (m - p.mu(l)).abs() < 1e-15);
            }
        }
    }

    #[test]
    fn constructor_rejects_unusable_curves() {
        assert!(matches!(Pacejka::new(f64::NAN, 2.0, 8.0), Err(PacejkaError::NotPositive { .. })));
        assert!(matches!(Pacejka::new(0.5, -2.0, 8.0), Err(PacejkaError::NotPositive { .. })));
        assert!(matches!(Pacejka::new(0.5, 0.9, 8.0), Err(PacejkaError::NoPeak { .. })));
        assert!(matches!(Pacejka::new(0.5, 1.01, 0.5), Err(PacejkaError::PeakBeyondLock { .. })));
        assert_eq!(Pacejka::new(0.8, 1.5344, 14.0326), Ok(Pacejka::DRY));
        // a curve with friction negative from slip tan(pi / 2.5) / 7.5 = 0.4104 on
        let Err(PacejkaError::NegativeBeforeLock { slip, .. }) = Pacejka::new(0.3, 2.5, 7.5) else {
            panic!("theta2 = 2.5, theta3 = 7.5 has negative friction before slip 1")
        };
        let raw = Pacejka { theta1: 0.3, theta2: 2.5, theta3: 7.5 };
        assert!(raw.mu(slip - 1e-9) > 0.0 && raw.mu(slip + 1e-9) < 0.0 && slip < 1.0, "{slip}");
    }

    /// Every accepted curve is non-negative and single-peaked on [0, 1] (a grid over the
    /// coefficients, each curve sampled at 2 001 slips): the rule of [`Pacejka::new`] is the
    /// physical one, and refuses only curves that break it.
    #[test]
    fn accepted_curves_are_non_negative_and_single_peaked_and_the_refused_ones_are_not() {
        for i in 0..60 {
            for j in 0..60 {
                let (theta2, theta3) = (1.0 + 0.05 * (i + 1) as f64, 0.5 * (j + 1) as f64);
                let raw = Pacejka { theta1: 0.5, theta2, theta3 };
                let mu: Vec<f64> = (0..=2000).map(|k| raw.mu(k as f64 / 2000.0)).collect();
                let non_negative = mu.iter().all(|&m| m >= -1e-12);
                let rises_then_falls = mu.windows(2).skip_while(|w| w[1] >= w[0]).all(|w| w[1] <= w[0]);
                match Pacejka::new(0.5, theta2, theta3) {
                    Ok(_) => assert!(non_negative && rises_then_falls, "theta2 {theta2}, theta3 {theta3}"),
                    Err(PacejkaError::NegativeBeforeLock { .. }) => {
                        assert!(!non_negative, "theta2 {theta2}, theta3 {theta3} refused but non-negative")
                    }
                    Err(_) => {}
                }
            }
        }
    }
}
