use crate::nmpc::{Nmpc, NmpcConfig, SqpMode};
use crate::pbm::{Pbm, PbmConfig};
use antiskid_model::{AircraftParams, Surface, WHEELS};
use antiskid_shared_types::{Estimate, RunwayEstimate};
use proptest::prelude::*;

fn runway(surface: usize, eta_opt: f64) -> RunwayEstimate {
    let s = &Surface::paper_set()[surface];
    RunwayEstimate {
        surface: surface as u32,
        theta: [s.curve.theta1, s.curve.theta2, s.curve.theta3],
        optimal_slip: s.optimal_slip,
        eta_opt,
        ..RunwayEstimate::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// For any state and input in range, the NMPC (both SQP modes) and the PBM return finite
    /// torques in [0, Tmax], over several consecutive samples.
    #[test]
    fn every_controller_returns_finite_torques_in_range(
        v in 0.5f64..90.0,
        slips in proptest::array::uniform4(-0.05f64..1.0),
        etas in proptest::array::uniform4(-5.0f64..5.0),
        surface in 0usize..3,
        eta_opt in 0.0f64..1.0,
        alpha in 0.0f64..=1.0,
        converged in any::<bool>(),
    ) {
        let p = AircraftParams::default();
        let cfg = NmpcConfig { sqp: if converged { SqpMode::Converged } else { SqpMode::Rti }, ..NmpcConfig::default() };
        let mut nmpc = Nmpc::new(cfg, p, 138_000.0, alpha, 0.005);
        let mut pbm = Pbm::new(PbmConfig { alpha, ..PbmConfig::default() }, 138_000.0, 0.005);
        let rw = runway(surface, eta_opt);
        for k in 0..4u64 {
            let est = Estimate { step: k, v_mps: v, slip: slips, eta: etas, ..Estimate::default() };
            let out = nmpc.command(&est, &rw);
            let t2 = pbm.command(&est, &rw);
            for i in 0..WHEELS {
                prop_assert!(out.torque[i].is_finite() && (0.0..=138_000.0).contains(&out.torque[i]), "{:?}", out);
                prop_assert!(t2[i].is_finite() && (0.0..=138_000.0).contains(&t2[i]));
            }
        }
    }
}

/// A NaN in the estimate never reaches the torque.
#[test]
fn nan_estimates_give_finite_torques() {
    let p = AircraftParams::default();
    let mut nmpc = Nmpc::new(NmpcConfig::default(), p, 138_000.0, 0.5, 0.005);
    let mut pbm = Pbm::new(PbmConfig::default(), 138_000.0, 0.005);
    let rw = runway(0, 0.5);
    let est = Estimate { v_mps: 50.0, slip: [f64::NAN, 0.1, 0.1, 0.1], eta: [0.5, f64::NAN, 0.5, 0.5], ..Estimate::default() };
    let out = nmpc.command(&est, &rw);
    assert!(out.torque.iter().all(|t| t.is_finite() && (0.0..=138_000.0).contains(t)), "{out:?}");
    assert!(pbm.command(&est, &rw).iter().all(|t| t.is_finite() && (0.0..=138_000.0).contains(t)));
}
