//! A stage binary started by hand with wrong or missing arguments prints its usage and exits 2.

use std::process::Command;

#[test]
fn stage_binaries_print_usage_and_exit_2_on_bad_arguments() {
    let bins = [
        env!("CARGO_BIN_EXE_plant"),
        env!("CARGO_BIN_EXE_estimator"),
        env!("CARGO_BIN_EXE_identifier"),
        env!("CARGO_BIN_EXE_nmpc"),
    ];
    let cases: [&[&str]; 5] = [
        &[],
        &["--mode", "fast", "--prefix", "x", "--config", "c.toml"],
        &["--mode", "lockstep", "--prefix", "x"],
        &["--mode", "lockstep", "--prefix", "a/b", "--config", "/nonexistent.toml"],
        &["--bogus"],
    ];
    for bin in bins {
        for args in cases {
            let o = Command::new(bin).args(args).output().unwrap();
            assert_eq!(o.status.code(), Some(2), "{bin} {args:?}");
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(err.contains("error:"), "{bin} {args:?}: {err}");
        }
        let o = Command::new(bin).arg("--help").output().unwrap();
        assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("Usage"));
    }
}
