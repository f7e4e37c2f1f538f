//! The runtime's tests, one integration-test binary: the crate itself is then compiled once,
//! not a second time in test mode (with its iceoryx2 code, about 40 s on the 2-core VM).
#![forbid(unsafe_code)]

mod domain {
    use antiskid_runtime::channel::{Receiver, Sender};
    use antiskid_runtime::domain::*;
    use std::os::unix::fs::PermissionsExt;
    use std::path::Path as StdPath;

    use antiskid_shared_types::ipc::{Header, SensorMsg, VALID};

    /// Two nodes of one domain exchange a sensor message; another domain with the same service
    /// name sees nothing; the domain's directory holds no node or service file afterwards.
    #[test]
    fn isolated_domains_exchange_fixed_layout_samples() {
        let tag = format!("t{}", std::process::id());
        let a = Domain::new(&format!("{tag}a")).unwrap();
        let b = Domain::new(&format!("{tag}b")).unwrap();
        let (_la, _lb) = (a.lock().unwrap(), b.lock().unwrap());
        {
            let plant = a.node("plant").unwrap();
            let est = a.node("estimator").unwrap();
            let other = b.node("estimator").unwrap();
            let publisher: Sender<SensorMsg> = a.sender(&plant, &a.names.sensor()).unwrap();
            // the sensor service admits one publisher: a second one (an intruder) is refused
            assert!(a.sender::<SensorMsg>(&est, &a.names.sensor()).is_err(), "a second publisher");
            let sub: Receiver<SensorMsg> = a.receiver(&est, &a.names.sensor()).unwrap();
            let sub_other: Receiver<SensorMsg> = b.receiver(&other, &a.names.sensor()).unwrap();
            for k in 1..=3u64 {
                let mut m = SensorMsg {
                    header: Header { step: k, seq: k, valid: VALID, ..Header::default() },
                    ..SensorMsg::default()
                };
                m.body.step = k;
                m.body.wheel_speed_radps = [180.0 - k as f64; 4];
                publisher.send(m).unwrap();
            }
            let got = sub.take_newest(|_| true).unwrap().expect("a sample");
            assert_eq!(got.header.step, 3);
            assert_eq!(got.body.wheel_speed_radps, [177.0; 4]);
            assert!(sub_other.take_newest(|_| true).unwrap().is_none(), "another domain must not see the data");
            a.restrict();
            for f in a.shm_files() {
                let mode = std::fs::metadata(format!("/dev/shm/{f}")).unwrap().permissions().mode();
                assert_eq!(mode & 0o077, 0, "{f}: {mode:o}");
            }
        }
        for d in [&a, &b] {
            // a clean exit leaves only the domain's global_mgmt file, which remove_leftovers takes
            let shm = d.shm_files();
            assert!(shm.iter().all(|f| f.ends_with("global_mgmt")), "{shm:?}");
            d.remove_leftovers();
            assert!(d.shm_files().is_empty());
            assert!(!StdPath::new(&d.root).exists());
        }
    }

    /// A prefix in use is refused; a dead run's files are removed, a live run's never.
    #[test]
    fn a_live_run_keeps_its_prefix_and_a_dead_run_is_cleaned() {
        let tag = format!("u{}", std::process::id());
        let live = Domain::new(&format!("{tag}live")).unwrap();
        let dead = Domain::new(&format!("{tag}dead")).unwrap();
        let lock = live.lock().unwrap();
        assert!(matches!(live.lock(), Err(LockError::InUse { .. })));
        for d in [&live, &dead] {
            std::fs::create_dir_all(&d.root).unwrap();
            std::fs::write(format!("{}x", d.root), "x").unwrap();
            std::fs::write(format!("/dev/shm/{}test", d.shm_prefix), "x").unwrap();
        }
        // the dead run: a lock file nobody holds
        drop(dead.lock().unwrap());
        let removed = remove_dead_runs().unwrap();
        assert!(removed.iter().any(|(p, n)| *p == dead.names.prefix && *n >= 2), "{removed:?}");
        assert!(!removed.iter().any(|(p, _)| *p == live.names.prefix));
        assert!(StdPath::new(&live.root).exists() && !live.shm_files().is_empty());
        assert!(!StdPath::new(&dead.root).exists() && dead.shm_files().is_empty());
        live.remove_leftovers();
        drop(lock);
        assert!(!live.lock_path().exists(), "the lock file goes with the lock");
    }

    /// A lock taken on a lock file its last holder unlinked guards nothing: it is refused, and
    /// the next attempt creates the file again and locks that one, which a second opener then
    /// finds held (the race that let a starting run's cleanup remove a live run's directory).
    #[test]
    fn a_lock_on_an_unlinked_lock_file_does_not_count() {
        let d = Domain::new(&format!("k{}", std::process::id())).unwrap();
        let path = d.lock_path();
        let held = d.lock().unwrap();
        // another process opened the file while it was held, and the holder's run then ended
        let opened = std::fs::File::open(&path).unwrap();
        drop(held);
        assert!(!path.exists());
        assert!(d.lock_opened(opened).unwrap().is_none(), "a lock on the unlinked file");
        let lock = d.lock().unwrap();
        assert!(path.exists(), "the lock file is there again");
        assert!(matches!(d.lock(), Err(LockError::InUse { .. })));
        drop(lock);
    }

    /// Only the empty segments nobody has open are abandoned: one held open (as by its creator
    /// between creating and sizing it) and a sized one stay.
    #[test]
    fn only_empty_segments_nobody_has_open_are_removed() {
        let d = Domain::new(&format!("e{}", std::process::id())).unwrap();
        let path = |n: &str| format!("/dev/shm/{}{n}", d.shm_prefix);
        let abandoned = std::fs::File::create(path("abandoned")).unwrap();
        drop(abandoned);
        let held = std::fs::File::create(path("held")).unwrap();
        std::fs::write(path("sized"), "x").unwrap();
        let out = d.remove_abandoned_segments();
        assert_eq!(out.removed, vec![format!("{}abandoned", d.shm_prefix)]);
        assert_eq!(out.kept, 1);
        assert!(!StdPath::new(&path("abandoned")).exists());
        assert!(StdPath::new(&path("held")).exists() && StdPath::new(&path("sized")).exists());
        drop(held);
        assert_eq!(d.remove_abandoned_segments().kept, 0, "closed, the held one is abandoned too");
        d.remove_leftovers();
        assert!(d.shm_files().is_empty());
    }
}

mod pairing {
    use antiskid_runtime::pairing::*;

    use std::cell::RefCell;
    use std::collections::VecDeque;

    #[derive(Clone, Copy, Debug, PartialEq)]
    struct S(u64);
    impl Stepped for S {
        fn step(&self) -> u64 {
            self.0
        }
    }

    /// A subscriber queue: `wait(s)` takes every waiting sample and returns the newest `≥ s`,
    /// like `Receiver::wait_for`; `None` when nothing acceptable is waiting (the end here).
    fn take_newest(q: &RefCell<VecDeque<S>>, s: u64) -> Option<S> {
        let mut found = None;
        while let Some(x) = q.borrow_mut().pop_front() {
            if x.0 >= s {
                found = Some(x);
            }
        }
        found
    }

    #[test]
    fn a_runway_result_that_ran_ahead_is_kept_until_its_estimate() {
        // estimate 1 is waiting; while the stage holds it, estimate 2 and runway 2 arrive
        // (the identifier skipped runway 1 after a stall of its own)
        let est = RefCell::new(VecDeque::from([S(1)]));
        let rw = RefCell::new(VecDeque::new());
        let mut p = Pairing::default();
        let mut est_calls = 0;
        let got = p.next(
            |s| {
                est_calls += 1;
                let e = take_newest(&est, s);
                if est_calls == 1 {
                    est.borrow_mut().push_back(S(2));
                    rw.borrow_mut().push_back(S(2));
                }
                e
            },
            |s| take_newest(&rw, s),
        );
        assert_eq!(got, Some((S(2), S(2))), "the pair of step 2 must be found with the runway result it already took");
        // and the stage then goes on normally
        est.borrow_mut().push_back(S(3));
        rw.borrow_mut().push_back(S(3));
        assert_eq!(p.next(|s| take_newest(&est, s), |s| take_newest(&rw, s)), Some((S(3), S(3))));
    }

    #[test]
    fn stale_estimates_are_skipped_and_the_newest_pair_is_used() {
        let est = RefCell::new(VecDeque::from([S(4), S(5), S(6)]));
        let rw = RefCell::new(VecDeque::from([S(4), S(5), S(6)]));
        let mut p = Pairing::default();
        assert_eq!(p.next(|s| take_newest(&est, s), |s| take_newest(&rw, s)), Some((S(6), S(6))));
        assert_eq!(p.next(|s| take_newest(&est, s), |s| take_newest(&rw, s)), None);
    }

    #[test]
    fn an_older_runway_result_is_replaced_by_a_wait_for_the_estimates_step() {
        let est = RefCell::new(VecDeque::from([S(8)]));
        let rw = RefCell::new(VecDeque::from([S(7), S(8)]));
        let mut p = Pairing::default();
        assert_eq!(p.next(|s| take_newest(&est, s), |s| take_newest(&rw, s)), Some((S(8), S(8))));
    }
}

mod sched {
    use antiskid_runtime::sched::*;

    /// A new thread runs on the normal policy; setting FIFO either works (and reads back as
    /// FIFO at that priority) or fails with a reason, and a refused or probed change leaves the
    /// caller's policy as it was.
    #[test]
    fn fifo_is_set_and_read_back_or_refused_with_a_reason() {
        std::thread::spawn(|| {
            let before = current();
            assert_ne!(before.policy, SCHED_FIFO, "a test thread starts on a normal policy");
            let probed = fifo_permitted(10);
            assert_eq!(current(), before, "the probe leaves the caller alone");
            match set_fifo(10) {
                Ok(()) => {
                    assert!(probed.is_ok());
                    assert_eq!(current(), Scheduling { policy: SCHED_FIFO, priority: 10 });
                    assert_eq!(current().to_string(), "fifo 10");
                }
                Err(e) => {
                    assert!(probed.is_err() && e.to_string().contains("SCHED_FIFO 10"), "{e}");
                    assert_eq!(current(), before);
                }
            }
            assert!(set_fifo(0).is_err() && set_fifo(100).is_err(), "outside 1..=99");
        })
        .join()
        .expect("the checks pass");
    }
}

mod wire {
    use antiskid_model::PlantState;
    use antiskid_model::integrator::{EnergyLedger, PeriodStats};
    use antiskid_model::signals::{Estimate, RunwayEstimate, SensorSample, WheelRunway};
    use antiskid_pipeline::{BrakeMode, Command, CommandKind, MonitorRule, Rejection, Row, Snapshot};
    use antiskid_plant::sensors::{EstimateError, NoiseSample, NoiseState};
    use antiskid_runtime::wire::*;
    use antiskid_shared_types::ipc::Header;
    use antiskid_shared_types::{CommandBody, EstimateBody, RowBody, RunwayBody, SensorBody, StateBody};

    /// Distinct values in every field, so that a swapped or dropped field shows.
    fn estimate(seed: f64) -> Estimate {
        let a = |k: f64| std::array::from_fn(|i| seed + k + i as f64 * 0.125);
        Estimate {
            step: 7,
            t_s: seed + 0.5,
            v_mps: seed + 0.75,
            slip: a(1.0),
            eta: a(2.0),
            omega_dot: a(3.0),
            mu: a(4.0),
            slope: a(5.0),
            slope_fresh: [true, false, true, true],
            load_wheel_n: seed + 6.0,
            eps: a(7.0),
            torque_nm: a(8.0),
            actuator_nm: a(9.0),
        }
    }

    fn runway(seed: f64, verdicts: (Option<usize>, Option<usize>)) -> RunwayEstimate {
        RunwayEstimate {
            step: 9,
            t_s: seed,
            surface: 2,
            fresh: true,
            by_slip_mu: verdicts.0,
            by_mu_slope: verdicts.1,
            theta: [seed + 1.0, seed + 2.0, seed + 3.0],
            optimal_slip: seed + 4.0,
            eta_opt: seed + 5.0,
            eps_ref: seed + 6.0,
            wheels: std::array::from_fn(|i| {
                let w = seed + 10.0 * (i + 1) as f64;
                WheelRunway {
                    surface: 3 - i,
                    theta: [w + 1.0, w + 2.0, w + 3.0],
                    optimal_slip: w + 4.0,
                    eta_opt: w + 5.0,
                    eps_ref: w + 6.0,
                }
            }),
        }
    }

    #[test]
    fn every_domain_value_survives_its_wire_form() {
        let e = estimate(0.3);
        assert_eq!(EstimateBody::from_domain(&e).to_domain(), e);
        for v in [(None, None), (Some(0), Some(3)), (None, Some(1))] {
            let r = runway(0.1, v);
            assert_eq!(RunwayBody::from_domain(&r).to_domain(), r);
        }
        let state = PlantState {
            step: 11,
            t: 0.055,
            x: 3.25,
            v: 71.5,
            omega: [1.0, 2.0, 3.0, 4.0],
            torque: [5.0, 6.0, 7.0, 8.0],
            locked: [false, true, false, true],
            segment: 2,
            energy: EnergyLedger { tyre_slip_j: 1.5, brake_j: 2.5, nose_rolling_j: 3.5, drag_j: 4.5, thrust_j: 5.5 },
        };
        assert_eq!(StateBody::from_domain(&state).to_domain(), state);
        let noise = NoiseState {
            word_pos: (7u128 << 64) | 12345,
            wheel_noise: [0.1, 0.2, 0.3, 0.4],
            ground_noise: -0.01,
            spike_left: 2,
            spike_value: 0.3,
        };
        let snap = Snapshot { state, last_cmd: [9.0, 10.0, 11.0, 12.0], noise };
        assert_eq!(snapshot_of(&snapshot_msg(Header::default(), &snap)), snap);
        let cmd = Command {
            step: 13,
            torque_nm: [100.0, 200.0, 300.0, 400.0],
            estimate: e,
            runway: runway(0.2, (Some(1), None)),
            identified: 1,
            eps_ref: f64::NAN,
            sqp_iterations: 3,
            qp_iterations: 17,
            solver_fallback: true,
        };
        let back = CommandBody::from_domain(&cmd).to_domain();
        assert!(back.eps_ref.is_nan());
        assert_eq!(Command { eps_ref: 0.0, ..back }, Command { eps_ref: 0.0, ..cmd });
        let refused = |rule, wheel| Some(Rejection { rule, wheel, torque_nm: 9e4, bound_nm: 3e3 });
        for (kind, mode, rejected) in [
            (CommandKind::Fresh, BrakeMode::Controller, None),
            (CommandKind::Fresh, BrakeMode::Fallback, refused(MonitorRule::Range, 1)),
            (CommandKind::Fresh, BrakeMode::Fallback, refused(MonitorRule::Slip, 3)),
            (CommandKind::Late, BrakeMode::Held, None),
            (CommandKind::Skipped, BrakeMode::Fallback, None),
            (CommandKind::Down, BrakeMode::Fallback, None),
        ] {
            let row = Row {
                step: 14,
                t: 0.07,
                x: 5.0,
                v: 70.0,
                surface: 1,
                wheel_surface: [1, 1, 0, 2],
                optimal_slip: [0.12, 0.13, 0.14, 0.15],
                omega: [21.0, 22.0, 23.0, 24.0],
                slip: [0.1, 0.2, 0.3, 0.4],
                torque: [31.0, 32.0, 33.0, 34.0],
                torque_cmd: [41.0, 42.0, 43.0, 44.0],
                mu: [0.5, 0.6, 0.7, 0.8],
                load_wheel: 9.0e4,
                load_front: 2.0e4,
                decel: 4.5,
                measured: SensorSample {
                    step: 14,
                    t_s: 0.07,
                    wheel_speed_radps: [51.0, 52.0, 53.0, 54.0],
                    ground_speed_mps: 69.5,
                    torque_applied_nm: [61.0, 62.0, 63.0, 64.0],
                },
                noise: NoiseSample {
                    wheel_speed_radps: [0.01, 0.02, 0.03, 0.04],
                    ground_speed_rel: -0.05,
                    estimate: EstimateError {
                        slip: [0.005, 0.006, 0.007, 0.008],
                        eta: [-0.001, -0.002, -0.003, -0.004],
                    },
                },
                estimate: e,
                runway: runway(0.4, (Some(2), Some(2))),
                identified: 2,
                eps_ref: 0.33,
                sqp_iterations: 2,
                qp_iterations: 9,
                solver_fallback: false,
                command: kind,
                brake_mode: mode,
                rejected,
                integrator: PeriodStats { substeps: 20, newton_iterations: 45, lock_redos: 1, newton_failures: 2 },
                last: kind == CommandKind::Late,
                halted: kind == CommandKind::Skipped,
            };
            assert_eq!(RowBody::from_domain(&row).to_domain(), row);
        }
        let m = SensorSample {
            step: 1,
            t_s: 0.005,
            wheel_speed_radps: [1.5, 2.5, 3.5, 4.5],
            ground_speed_mps: 71.9,
            torque_applied_nm: [0.5; 4],
        };
        assert_eq!(SensorBody::from_domain(&m).to_domain(), m);
    }
}

mod timers {
    use antiskid_runtime::precise_timers;

    /// The timer slack is the calling thread's: set to 1 ns where it was the kernel's 50 µs.
    #[test]
    fn precise_timers_set_the_threads_timer_slack() {
        std::thread::spawn(|| {
            assert_ne!(nix::sys::prctl::get_timerslack().ok(), Some(1), "a new thread has the default slack");
            assert!(precise_timers());
            assert_eq!(nix::sys::prctl::get_timerslack().ok(), Some(1));
        })
        .join()
        .expect("the thread's checks pass");
    }
}
