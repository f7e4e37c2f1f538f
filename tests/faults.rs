//! Fault tolerance with real processes: services killed, hung or fed NaN in the
//! middle of the mixed-runway stop. Lockstep mode, so every run is deterministic; plus one
//! realtime smoke. What is asserted: the stop completes, no wheel locks, no trace step is
//! missing, every fault is detected and recovered from (recovery in simulated time), no NaN
//! reaches a torque, and nothing of the run is left behind.

use crate::common;
use common::*;
use std::path::Path;

/// Run `antiskid run` with `args` and return the output directory's summary.
fn run_with(name: &str, extra: &[&str]) -> (std::path::PathBuf, serde_json::Value) {
    let dir = scratch(name);
    let prefix = format!("f{}{}", name.len(), std::process::id());
    let prefix = format!("{prefix}{}", &name[..name.len().min(8)]);
    let out = dir.join("out");
    let mut args = vec!["run", "--prefix", &prefix, "--out", out.to_str().unwrap(), "--quiet"];
    args.extend_from_slice(extra);
    let o = antiskid(&args);
    assert!(
        o.status.success(),
        "{name}: {}\n{}",
        String::from_utf8_lossy(&o.stderr),
        String::from_utf8_lossy(&o.stdout)
    );
    assert_clean(&prefix);
    let s = summary(&out);
    (out, s)
}

/// The stop completed, no wheel locked, every step is in the trace, no torque is NaN.
fn assert_safe_and_complete(name: &str, out: &Path, s: &serde_json::Value) {
    for r in &assert_complete(name, out, s) {
        for (k, v) in r {
            if k.starts_with("torque") {
                assert!(v.parse::<f64>().is_ok_and(f64::is_finite), "{name}: {k} = {v} at t = {}", r["t_s"]);
            }
        }
    }
}

fn faults(s: &serde_json::Value) -> &Vec<serde_json::Value> {
    s["services"]["faults"].as_array().expect("faults")
}

/// One service killed at three moments of the mixed-runway stop: early on dry, just after the
/// dry → wet change (5 s) and just after the wet → ice change (10 s).
fn killed_three_times(service: &str) {
    let spec = format!("{service}@2,{service}@5.01,{service}@10.01");
    let (out, s) = run_with(&format!("kill-{service}"), &["--mode", "lockstep", "--kill", &spec]);
    assert_safe_and_complete(service, &out, &s);
    let f = faults(&s);
    assert_eq!(f.len(), 3, "{f:?}");
    for r in f {
        assert_eq!(r["kind"], "kill");
        assert_eq!(r["outcome"], "recovered", "{r}");
        assert_eq!(r["restarts"], 1, "{r}");
        assert!(r["detected_by"].as_str().unwrap().contains("reaped"), "{r}");
        assert!(r["restart_wall_ms"].as_f64().is_some(), "{r}");
        // back in the loop within 50 ms of simulated time
        let rec = r["recovery_ms"].as_f64().expect("recovery time");
        assert!(rec <= 50.0, "{service}: recovery {rec} ms: {r}");
    }
    let st = &s["services"]["stages"].as_array().unwrap().iter().find(|x| x["stage"] == service).unwrap().clone();
    assert_eq!(st["restarts"], 3);
    // the braking cost is small and reported against the same stop without faults
    let ff = &s["fault_free"];
    assert!(ff["efficiency_cost_pp"].as_f64().unwrap() < 0.5, "{ff}");
    assert!(ff["extra_stop_distance_m"].as_f64().unwrap() < 5.0, "{ff}");
}

#[test]
fn the_plant_killed_three_times_resumes_from_its_snapshot() {
    killed_three_times("plant");
}

#[test]
fn the_estimator_killed_three_times_is_restarted() {
    killed_three_times("estimator");
}

#[test]
fn the_identifier_killed_three_times_is_restarted() {
    killed_three_times("identifier");
}

#[test]
fn the_nmpc_killed_three_times_is_restarted() {
    killed_three_times("nmpc");
}

/// A SIGSTOPped NMPC is found by its missing output; the brake unit's fallback law brakes;
/// when it continues the loop takes it back. A stage hung longer than
/// `services.hang_kill_after_ms` is killed and restarted.
#[test]
fn hung_stages_are_detected_and_recovered_from() {
    let (out, s) = run_with("hang", &["--mode", "lockstep", "--hang", "nmpc@5.01+0.3,estimator@12+1.5"]);
    assert_safe_and_complete("hang", &out, &s);
    let f = faults(&s);
    assert_eq!(f.len(), 2, "{f:?}");
    assert_eq!(f[0]["kind"], "hang");
    assert!(f[0]["detected_by"].as_str().unwrap().contains("missing output"), "{}", f[0]);
    assert_eq!(f[0]["restarts"], 0, "continued, not restarted: {}", f[0]);
    assert_eq!(f[0]["outcome"], "recovered");
    let rec = f[0]["recovery_ms"].as_f64().unwrap();
    assert!((300.0..=350.0).contains(&rec), "back once it continues: {rec} ms");
    // 1.5 s is longer than hang_kill_after_ms (1 s): killed, restarted
    assert_eq!(f[1]["restarts"], 1, "{}", f[1]);
    assert_eq!(f[1]["outcome"], "recovered");
    let rows = trace(&out);
    assert!(rows.iter().any(|r| r["mode"] == "fallback"), "the fallback law braked during the hang");
    assert!(s["services"]["down_steps"].as_u64().unwrap() >= 59);
}

#[test]
fn chaos_with_a_fixed_seed_is_reproducible_and_every_fault_is_recovered_from() {
    let (a, sa) = run_with("chaos-a", &["--mode", "lockstep", "--chaos", "7", "--chaos-faults", "6"]);
    let (b, _) = run_with("chaos-b", &["--mode", "lockstep", "--chaos", "7", "--chaos-faults", "6"]);
    assert_safe_and_complete("chaos", &a, &sa);
    let f = faults(&sa);
    assert_eq!(f.len(), 6, "{f:?}");
    for r in f {
        assert_eq!(r["outcome"], "recovered", "{r}");
    }
    assert!(same_trace(&a, &b), "the same chaos seed must give the same trace in lockstep mode");
}

#[test]
fn nan_samples_are_rejected_and_never_reach_a_torque() {
    let (out, s) = run_with("nan", &["--mode", "lockstep", "--nan", "plant@3,estimator@6,identifier@9,nmpc@12"]);
    assert_safe_and_complete("nan", &out, &s);
    let st = s["services"]["stages"].as_array().unwrap();
    let rejected = |name: &str| st.iter().find(|x| x["stage"] == name).unwrap()["rejected"].as_u64().unwrap();
    // plant NaN -> estimator; estimator NaN -> identifier and NMPC; identifier NaN -> NMPC;
    // NMPC NaN torque -> the plant
    assert_eq!(rejected("estimator"), 1);
    assert_eq!(rejected("identifier"), 1);
    assert_eq!(rejected("nmpc"), 2);
    assert_eq!(rejected("plant"), 1);
    // each fault is judged by its own consumers
    let f = faults(&s);
    assert_eq!(f.len(), 4);
    for (r, consumers) in f.iter().zip([&["estimator"][..], &["identifier", "nmpc"], &["nmpc"], &["plant"]]) {
        assert_eq!(r["kind"], "nan");
        assert!(r["outcome"].as_str().unwrap().starts_with("rejected by its consumers"), "{r}");
        let by = r["rejected_by"].as_object().expect("per-consumer counts");
        assert_eq!(by.keys().map(String::as_str).collect::<Vec<_>>(), consumers, "{r}");
        assert!(by.values().all(|n| n.as_u64().unwrap() >= 1), "{r}");
    }
}

#[test]
fn an_exhausted_restart_policy_leaves_the_stop_to_the_fallback_law() {
    let dir = scratch("exhausted-cfg");
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, "[services.nmpc]\nmax_restarts = 1\n").unwrap();
    let (out, s) =
        run_with("exhausted", &["--mode", "lockstep", "--config", cfg.to_str().unwrap(), "--kill", "nmpc@3,nmpc@4"]);
    assert_safe_and_complete("exhausted", &out, &s);
    let f = faults(&s);
    assert_eq!(f[0]["outcome"], "recovered");
    assert!(f[1]["outcome"].as_str().unwrap().contains("exhausted"), "{}", f[1]);
    assert!(s["fallback_steps"].as_u64().unwrap() > 4000, "the fallback law braked the rest of the stop");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_plant_that_may_not_restart_ends_the_run_with_a_clear_error_and_leaves_nothing() {
    let dir = scratch("plant-never");
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, "[services.plant]\nrestart = \"never\"\n").unwrap();
    let prefix = format!("pn{}", std::process::id());
    let o = run_stop("lockstep", &cfg, &prefix, &dir.join("out"), &["--kill", "plant@1"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("plant") && err.contains("restart = never"), "{err}");
    assert_clean(&prefix);
    // what was braked is written: the trace up to the kill and a summary that says the stop
    // did not complete
    let out = dir.join("out");
    let rows = trace(&out);
    assert!((190..=201).contains(&rows.len()), "{} rows", rows.len());
    assert_eq!(summary(&out)["stopped"], false);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_fault_specs_are_refused_before_anything_starts() {
    let prefix = format!("bf{}", std::process::id());
    for (args, needle) in [
        (vec!["--kill", "pump@3"], "unknown service"),
        (vec!["--hang", "nmpc@3"], "SECONDS+DURATION"),
        (vec!["--nan", "nmpc@x"], "number of seconds"),
    ] {
        let mut a = vec!["run", "--prefix", &prefix, "--quiet"];
        a.extend(args.iter());
        let o = antiskid(&a);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(needle),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert_clean(&prefix);
    }
}

/// Realtime smoke: the NMPC killed in the middle of a short stop; the brake unit brakes on its
/// own until the restarted NMPC is back. Timing varies on this VM, so only outcomes are asserted
/// (the stop completes, no wheel locks, no row is lost, the kill is recovered from), never a
/// time, and not the number of faults found (a stall of the machine may add a "hung" record).
#[test]
fn a_realtime_run_survives_a_killed_nmpc() {
    let dir = scratch("rt-kill");
    let cfg = brief_config(&dir);
    let (out, s) = run_with("rtkill", &["--mode", "realtime", "--config", cfg.to_str().unwrap(), "--kill", "nmpc@1.2"]);
    assert_eq!(s["stopped"], true);
    assert_eq!(s["locked_wheel_events"], 0);
    let kills: Vec<&serde_json::Value> = faults(&s).iter().filter(|r| r["kind"] == "kill").collect();
    // on a failure, every fault record (a stall of the machine may add hung records that
    // explain an exhausted policy)
    let all = serde_json::Value::Array(faults(&s).to_vec());
    assert_eq!(kills.len(), 1, "{all}");
    assert!(kills[0]["restarts"].as_u64().unwrap() >= 1, "{all}");
    assert_eq!(kills[0]["outcome"], "recovered", "{all}");
    let rows = trace(&out);
    assert_eq!(rows.len() as u64 + s["services"]["missing_rows"].as_u64().unwrap(), s["steps"].as_u64().unwrap() + 1);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A stage killed exactly at a surface change, when the wheels are deep past the new surface's
/// peak: the brake unit does not hold the controller's last torque (which would lock them) but
/// takes over at once from a released brake; no wheel locks.
#[test]
fn a_stage_killed_at_a_surface_change_locks_no_wheel() {
    let dir = scratch("kill-at-change");
    let cfg = short_config(&dir);
    for kill in ["nmpc@1.005,identifier@2.005", "estimator@1.005,nmpc@2.0"] {
        let (out, s) = run_with(
            &format!("chg{}", kill.len()),
            &["--mode", "lockstep", "--config", cfg.to_str().unwrap(), "--kill", kill],
        );
        assert_safe_and_complete(kill, &out, &s);
        // the kills are recovered; a command the brake unit's monitor lane refused meanwhile (a
        // restarted identifier's verdict behind the new surface) is its protection, not a fault
        let all = faults(&s);
        let kills: Vec<_> = all.iter().filter(|r| r["kind"] == "kill").collect();
        assert!(kills.len() == 2 && kills.iter().all(|r| r["outcome"] == "recovered"), "{kill}: {all:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A stage that dies for good before a sudden grip drop at speed (the `short` stop: killed on dry
/// at 0.5 s, dry → wet at 1 s and 19.4 m/s, then ice; `restart = "never"`): the brake unit's law
/// brakes the rest of the stop and locks no wheel. (With `services.fallback_law = "msd-pbm"`, the
/// law before, each of these locked all four wheels at the dry → wet change: a clean-clone CI run
/// met it when an identifier's restarts did not come back in time.)
#[test]
fn a_stage_dead_for_good_before_a_grip_drop_leaves_a_stop_without_a_lock() {
    let dir = scratch("dead-for-good");
    for stage in ["estimator", "identifier", "nmpc"] {
        let cfg = dir.join(format!("{stage}.toml"));
        let mut text = std::fs::read_to_string(short_config(&dir)).unwrap();
        text.push_str(&format!("[services.{stage}]\nrestart = \"never\"\n"));
        std::fs::write(&cfg, text).unwrap();
        let kill = format!("{stage}@0.5");
        let (out, s) = run_with(
            &format!("never-{stage}"),
            &["--mode", "lockstep", "--config", cfg.to_str().unwrap(), "--kill", &kill],
        );
        assert_safe_and_complete(stage, &out, &s);
        assert!(faults(&s)[0]["outcome"].as_str().unwrap().contains("never"), "{stage}: {}", faults(&s)[0]);
        assert!(s["fallback_steps"].as_u64().unwrap() > 2000, "{stage}: the fallback law braked the rest of the stop");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
