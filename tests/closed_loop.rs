//! Closed-loop stops with the paper's controllers on the mixed runway (single process,
//! simulated time, deterministic): no locked wheel, and the stop close to the oracle's.

use antiskid_config::{Config, ControllerName};
use antiskid_pipeline::simulate;

fn run(controller: ControllerName, ideal: bool) -> antiskid_model::metrics::Metrics {
    let mut cfg = Config::embedded_default();
    cfg.controller.ideal_identification = ideal;
    simulate(&cfg, controller, &mut |_| {}).metrics
}

#[test]
fn nmpc_controllers_stop_on_the_mixed_runway_without_locking_near_the_oracle() {
    let oracle = run(ControllerName::Oracle, false);
    for (controller, ideal) in
        [(ControllerName::MsdNmpc, false), (ControllerName::SlipNmpc, false), (ControllerName::SlipNmpc, true)]
    {
        let m = run(controller, ideal);
        let ratio = m.stop_distance_m / oracle.stop_distance_m;
        println!(
            "{} ({}): efficiency {:.2} %, stop {:.2} m, ratio {ratio:.4}, identification {:.2} %",
            controller.as_str(),
            if ideal { "ideal" } else { "identified" },
            m.efficiency * 100.0,
            m.stop_distance_m,
            m.identification_accuracy * 100.0
        );
        assert!(m.stopped);
        assert_eq!(m.locked_wheel_events, 0, "{}", controller.as_str());
        assert!(m.efficiency > 0.9734, "{}: below the paper's 97.34 %: {}", controller.as_str(), m.efficiency);
        assert!(ratio < 1.01, "{}: stop ratio {ratio}", controller.as_str());
        if !ideal {
            assert!(m.identification_accuracy > 0.95, "identification {}", m.identification_accuracy);
            for c in &m.surface_changes {
                // the identifier's goal: a lag no longer than its window T + 50 ms
                let bound = Config::embedded_default().identifier.window_s + 0.05;
                assert!(c.identification_lag_s.is_some_and(|l| l <= bound + 1e-9), "{c:?}");
            }
        }
    }
}

/// The tuned MSD-PBM baseline stops without locking a wheel, below the NMPC (the paper's
/// ranking) and above the paper's 95.61 %.
#[test]
fn msd_pbm_stops_without_locking_below_the_nmpc() {
    let pbm = run(ControllerName::MsdPbm, false);
    let nmpc = run(ControllerName::MsdNmpc, false);
    println!("msd-pbm: efficiency {:.2} %, stop {:.2} m", pbm.efficiency * 100.0, pbm.stop_distance_m);
    assert!(pbm.stopped);
    assert_eq!(pbm.locked_wheel_events, 0);
    assert!(pbm.efficiency > 0.9561, "{}", pbm.efficiency);
    assert!(pbm.efficiency < nmpc.efficiency && pbm.stop_distance_m > nmpc.stop_distance_m);
}

/// The causal reference lies between the clairvoyant oracle and every real controller: it
/// stops no shorter than the oracle (it learns each change a period later) and no longer than
/// the NMPC, on the mixed runway.
#[test]
fn the_causal_reference_lies_between_the_oracle_and_the_nmpc() {
    let oracle = run(ControllerName::Oracle, false);
    let causal = run(ControllerName::OracleCausal, false);
    let nmpc = run(ControllerName::MsdNmpc, false);
    println!(
        "stop: oracle {:.3} m, causal {:.3} m, msd-nmpc {:.3} m",
        oracle.stop_distance_m, causal.stop_distance_m, nmpc.stop_distance_m
    );
    assert!(causal.stopped && causal.locked_wheel_events == 0);
    assert!(causal.stop_distance_m >= oracle.stop_distance_m, "the causal reference beat the clairvoyant oracle");
    assert!(causal.stop_distance_m <= nmpc.stop_distance_m);
    assert!(causal.efficiency <= oracle.efficiency && causal.efficiency >= nmpc.efficiency);
}
