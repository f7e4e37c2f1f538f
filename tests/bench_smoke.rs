//! Smoke tests of the measuring commands: `bench --quick` and `run --profile` produce their
//! files with every key. Benchmarks are not tests: no time is asserted.

use crate::common;
use common::*;

#[test]
fn bench_quick_writes_bench_json_with_every_key() {
    let dir = scratch("bench");
    let cfg = brief_config(&dir);
    let out = dir.join("out");
    let o = antiskid(&["bench", "--quick", "--config", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let b: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("bench.json")).unwrap()).unwrap();
    for key in ["nmpc_rti_us", "nmpc_sqp_us", "end_to_end_us"] {
        for q in ["p50", "p99", "max"] {
            assert!(b[key][q].as_f64().is_some_and(|v| v > 0.0), "{key}.{q}: {}", b[key]);
        }
    }
    for key in ["ipc_floor_hop_us", "project_hop_us"] {
        for q in ["p50", "p99"] {
            assert!(b[key][q].as_f64().is_some_and(|v| v > 0.0), "{key}.{q}");
        }
    }
    assert!(b["sleep_loop_during_stop_wakes"].as_u64().is_some_and(|n| n >= 1), "the loop ran during the stop");
    for key in ["sleep_loop_lateness_us", "sleep_loop_during_stop_us", "plant_tick_lateness_us"] {
        for q in ["p50", "p99", "max", "over_1ms_ratio"] {
            assert!(b[key][q].as_f64().is_some(), "{key}.{q}");
        }
    }
    assert!(b["lockstep_wall_s"].as_f64().unwrap() > 0.0);
    assert!(b["simulate_wall_s"].as_f64().unwrap() > 0.0);
    let par = &b["parallel_runs"];
    assert!(par["jobs"].as_u64().is_some_and(|j| j >= 1), "{par}");
    assert!(par["runs"].as_u64().is_some_and(|r| r >= 8), "{par}");
    for key in ["serial_wall_s", "parallel_wall_s"] {
        assert!(par[key].as_f64().is_some_and(|v| v > 0.0), "parallel_runs.{key}");
    }
    assert!(b["nmpc_rti_checked_fallbacks"].as_u64().is_some());
    let k = &b["realtime_1khz"];
    assert!(k["steps"].as_u64().is_some_and(|s| s > 0), "{k}");
    // the 1 kHz stop's trace, one row per step
    let trace = std::fs::read_to_string(out.join("realtime-1khz-trace.csv")).unwrap();
    assert_eq!(trace.lines().count() as u64, k["steps"].as_u64().unwrap() + 1, "header and one row per step");
    for key in ["late_commands", "skipped_periods", "locked_wheel_events"] {
        assert!(k[key].as_u64().is_some(), "realtime_1khz.{key}");
    }
    assert!(k["skipped_periods"].as_u64() <= k["late_commands"].as_u64(), "{k}");
    // the hypervisor's steal time over each realtime stop (this machine has /proc/stat)
    for steal in [&k["host_steal_s"], &b["host_steal_during_stop_s"]] {
        assert!(steal.as_f64().is_some_and(|s| s >= 0.0), "{steal}");
    }
    assert!(k["efficiency"].as_f64().is_some_and(|e| e > 0.0), "{k}");
    assert_eq!(b["targets"].as_array().unwrap().len(), 10);
    assert!(String::from_utf8_lossy(&o.stdout).contains("ratio"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `run --profile` writes its histograms and its figure. Where the test may (root and `unshare`),
/// the run has no font at all: a private mount namespace with empty directories over the
/// system's font directories and fontconfig's configuration, so the figure's text must come from
/// the font compiled into the binary (plotters' font-kit stack failed here: "No such font:
/// sans-serif", exit 1, a blank PNG).
#[test]
fn run_profile_writes_latency_json_and_png() {
    let dir = scratch("profile");
    let cfg = brief_config(&dir);
    let out = dir.join("out");
    let prefix = format!("bs{}", std::process::id());
    let o = if private_mounts_possible() {
        let hide = "for d in /usr/share/fonts /usr/local/share/fonts /etc/fonts; do \
                    if [ -d $d ]; then mount -t tmpfs tmpfs $d || exit 90; fi; done; \
                    [ -z \"$(ls -A /usr/share/fonts 2>/dev/null)\" ] || exit 91; \
                    ! command -v fc-list >/dev/null || [ -z \"$(fc-list 2>/dev/null)\" ] || exit 92";
        let (c, d) = (cfg.to_str().unwrap(), out.to_str().unwrap());
        antiskid_in_private_mounts(
            hide,
            &["run", "--mode", "lockstep", "--config", c, "--prefix", &prefix, "--out", d, "--quiet", "--profile"],
        )
    } else {
        eprintln!("not root or no unshare: the run sees the system's fonts");
        run_stop("lockstep", &cfg, &prefix, &out, &["--profile"])
    };
    assert!(o.status.success(), "{:?}: {}", o.status, String::from_utf8_lossy(&o.stderr));
    assert_clean(&prefix);
    let l: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("latency.json")).unwrap()).unwrap();
    let q = l["quantities"].as_array().unwrap();
    let steps = summary(&out)["steps"].as_u64().unwrap();
    for name in [
        "plant->estimator",
        "estimator",
        "estimator->identifier",
        "identifier",
        "estimator/identifier->nmpc",
        "nmpc",
        "nmpc->plant",
        "end_to_end",
    ] {
        let f = q.iter().find(|f| f["name"] == name).unwrap_or_else(|| panic!("{name} missing"));
        // every lockstep step has a fresh torque, so a whole timeline
        assert_eq!(f["count"].as_u64().unwrap(), steps + 1, "{name}");
        for k in ["p50_us", "p90_us", "p99_us", "p999_us", "max_us"] {
            assert!(f[k].as_f64().is_some(), "{name}.{k}");
        }
    }
    // a real figure: a PNG with ink on it, not the blank canvas of a failed plot
    let decoder = png::Decoder::new(std::fs::File::open(out.join("latency.png")).unwrap());
    let mut reader = decoder.read_info().expect("a PNG");
    let mut pixels = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut pixels).expect("its pixels");
    let ink = pixels[..info.buffer_size()].chunks(3).filter(|p| p.iter().any(|&c| c < 128)).count();
    assert!(ink > 10_000, "latency.png has {ink} dark pixels: nothing drawn");
    let _ = std::fs::remove_dir_all(&dir);
}
