//! Fault injection for `antiskid run`: what to do to which stage and when.
//!
//! - `--kill SERVICE@SECONDS[,...]`: SIGKILL the stage when the stop reaches that simulated time.
//! - `--hang SERVICE@SECONDS+DURATION[,...]`: SIGSTOP it then, SIGCONT after `DURATION` seconds
//!   (simulated time; wall time for the plant, whose hang stops simulated time in lockstep).
//! - `--nan SERVICE@SECONDS[,...]`: the stage publishes its output of that step with a NaN in it
//!   (the plant: the ground speed; the estimator: a friction estimate; the identifier: the
//!   optimal slip; the NMPC: a torque). The consumers must reject it.
//! - `--chaos SEED`: random kills and hangs of random services at random times, reproducible
//!   from the seed (ChaCha8).
//!
//! A fault fires when the supervisor receives the trace row of the first step at or after its
//! time, before the next step starts (in lockstep exactly there; in realtime within a period).

use antiskid_shared_types::ipc::Stage;
use rand::{Rng, SeedableRng};

pub use antiskid_supervisor_core::{Fault, FaultKind};

fn stage_of(flag: &str, item: &str, name: &str) -> Result<Stage, String> {
    name.parse().map_err(|e| format!("{flag} {item:?}: {e}"))
}

fn seconds(flag: &str, item: &str, what: &str, text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("{flag} {item:?}: {what} {text:?} must be a number of seconds >= 0")),
    }
}

/// Parse the value of `--kill`, `--hang` or `--nan` (`flag` names it in errors).
pub fn parse(flag: &str, value: &str) -> Result<Vec<Fault>, String> {
    let mut out = Vec::new();
    for item in value.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (name, when) = item.split_once('@').ok_or_else(|| {
            format!("{flag} {item:?}: expected SERVICE@SECONDS{}", if flag == "--hang" { "+DURATION" } else { "" })
        })?;
        let stage = stage_of(flag, item, name.trim())?;
        let fault = if flag == "--hang" {
            let (at, dur) =
                when.split_once('+').ok_or_else(|| format!("{flag} {item:?}: expected SERVICE@SECONDS+DURATION"))?;
            let duration_s = seconds(flag, item, "DURATION", dur)?;
            if duration_s <= 0.0 {
                return Err(format!("{flag} {item:?}: DURATION {dur:?} must be > 0"));
            }
            Fault { kind: FaultKind::Hang { duration_s }, stage, at_s: seconds(flag, item, "SECONDS", at)? }
        } else {
            let kind = if flag == "--nan" { FaultKind::Nan } else { FaultKind::Kill };
            Fault { kind, stage, at_s: seconds(flag, item, "SECONDS", when)? }
        };
        out.push(fault);
    }
    if out.is_empty() {
        return Err(format!("{flag} {value:?}: no fault given"));
    }
    Ok(out)
}

/// Every fault of `flag` within the stop's simulated time (`simulation.max_time_s`): one beyond it
/// could never fire, and a hang longer than the stop could never end.
pub fn within(flag: &str, faults: &[Fault], max_time_s: f64) -> Result<(), String> {
    for f in faults {
        if f.at_s > max_time_s {
            return Err(format!(
                "{flag} {}@{}: the time is beyond simulation.max_time_s ({max_time_s} s)",
                f.stage.name(),
                f.at_s
            ));
        }
        if let FaultKind::Hang { duration_s } = f.kind
            && duration_s > max_time_s
        {
            return Err(format!(
                "{flag} {}@{}+{duration_s}: DURATION must be <= simulation.max_time_s ({max_time_s} s)",
                f.stage.name(),
                f.at_s
            ));
        }
    }
    Ok(())
}

/// `n` random kills and hangs of random stages between 0.5 s and `until_s` of braking, from
/// `seed`: the same seed gives the same faults. Hangs last 50–400 ms; faults are at least
/// 0.3 s apart, so that each is recovered from before the next.
pub fn chaos(seed: u64, n: usize, until_s: f64) -> Vec<Fault> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut faults: Vec<Fault> = Vec::new();
    let mut tries = 0;
    while faults.len() < n && tries < 10_000 {
        tries += 1;
        let at_s = (rng.random_range(0.5..until_s.max(0.6)) * 1000.0).round() / 1000.0;
        let stage = Stage::ALL[rng.random_range(0..4)];
        let kind = if rng.random_bool(0.6) {
            FaultKind::Kill
        } else {
            FaultKind::Hang { duration_s: (rng.random_range(0.05_f64..0.4) * 1000.0).round() / 1000.0 }
        };
        if faults.iter().all(|f| (f.at_s - at_s).abs() >= 0.3) {
            faults.push(Fault { kind, stage, at_s });
        }
    }
    faults.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    faults
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_kills_hangs_and_nans() {
        let k = parse("--kill", "nmpc@3.2, plant@5").unwrap();
        assert_eq!(
            k,
            vec![
                Fault { kind: FaultKind::Kill, stage: Stage::Nmpc, at_s: 3.2 },
                Fault { kind: FaultKind::Kill, stage: Stage::Plant, at_s: 5.0 }
            ]
        );
        let h = parse("--hang", "estimator@4+0.5").unwrap();
        assert_eq!(h, vec![Fault { kind: FaultKind::Hang { duration_s: 0.5 }, stage: Stage::Estimator, at_s: 4.0 }]);
        assert_eq!(parse("--nan", "identifier@1").unwrap()[0].kind, FaultKind::Nan);
    }

    #[test]
    fn bad_fault_specs_name_the_flag_the_item_and_the_rule() {
        for (flag, value, needles) in [
            ("--kill", "pump@3", &["--kill", "pump", "unknown service"][..]),
            ("--kill", "nmpc", &["--kill", "SERVICE@SECONDS"]),
            ("--kill", "nmpc@-1", &["-1", ">= 0"]),
            ("--kill", "nmpc@soon", &["soon", "number of seconds"]),
            ("--hang", "nmpc@3", &["--hang", "SECONDS+DURATION"]),
            ("--hang", "nmpc@3+0", &["DURATION", "> 0"]),
            ("--nan", "", &["no fault"]),
        ] {
            let e = parse(flag, value).expect_err(value);
            for n in needles {
                assert!(e.contains(n), "{flag} {value}: {e:?} lacks {n:?}");
            }
        }
    }

    #[test]
    fn faults_beyond_the_stop_are_refused() {
        let ok = parse("--kill", "nmpc@3").unwrap();
        assert!(within("--kill", &ok, 600.0).is_ok());
        let late = parse("--kill", "nmpc@1e9").unwrap();
        assert!(within("--kill", &late, 600.0).unwrap_err().contains("max_time_s"));
        let long = parse("--hang", "nmpc@2.3+1e300").unwrap();
        assert!(within("--hang", &long, 600.0).unwrap_err().contains("DURATION"));
    }

    #[test]
    fn chaos_is_reproducible_from_its_seed() {
        let a = chaos(7, 5, 20.0);
        assert_eq!(a, chaos(7, 5, 20.0));
        assert_ne!(a, chaos(8, 5, 20.0));
        assert_eq!(a.len(), 5);
        assert!(a.windows(2).all(|w| w[1].at_s - w[0].at_s >= 0.3));
        assert!(a.iter().all(|f| (0.5..20.0).contains(&f.at_s)));
    }
}
