//! Convergence of the plant integrator over whole stops: halving every step bound of the
//! integrator changes the stopping distance by less than 0.05 % and the slip efficiency by less
//! than 0.05 percentage points, for a controlled stop on the mixed runway (oracle) and
//! for stops that lock the wheels (constant torque on wet) or do not (constant torque on dry).

use antiskid_config::{Config, ControllerName};
use antiskid_pipeline::simulate;

fn compare(cfg: &Config, controller: ControllerName) -> (f64, f64) {
    let base = simulate(cfg, controller, &mut |_| {});
    let mut fine = cfg.clone();
    fine.simulation.integrator = cfg.simulation.integrator.halved();
    let half = simulate(&fine, controller, &mut |_| {});
    let (a, b) = (&base.metrics, &half.metrics);
    assert!(a.stopped && b.stopped);
    let dist_pct = (a.stop_distance_m - b.stop_distance_m).abs() / b.stop_distance_m * 100.0;
    let eff_pp = (a.efficiency - b.efficiency).abs() * 100.0;
    println!(
        "{:<9} {:<6}: stop {:.4} m vs {:.4} m ({dist_pct:.2e} %), efficiency {:.5} vs {:.5} ({eff_pp:.2e} pp)",
        controller.as_str(),
        cfg.scenario,
        a.stop_distance_m,
        b.stop_distance_m,
        a.efficiency * 100.0,
        b.efficiency * 100.0
    );
    (dist_pct, eff_pp)
}

fn scenario(name: &str, surface: &str) -> Config {
    let text = format!("scenario = \"{name}\"\n[[runway.segments]]\nsurface = \"{surface}\"\n");
    Config::from_toml_str(&text).unwrap()
}

#[test]
fn halving_the_integrator_step_changes_results_by_less_than_the_bounds() {
    let cases = [
        (Config::embedded_default(), ControllerName::Oracle),
        (scenario("dry", "dry"), ControllerName::Constant),
        (scenario("wet", "wet"), ControllerName::Constant),
    ];
    for (cfg, controller) in cases {
        let (dist_pct, eff_pp) = compare(&cfg, controller);
        assert!(dist_pct < 0.05, "{}: stop distance changed {dist_pct} %", cfg.scenario);
        assert!(eff_pp < 0.05, "{}: efficiency changed {eff_pp} pp", cfg.scenario);
    }
}
