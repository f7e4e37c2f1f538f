//! Micro-benchmarks of the stages on the recorded inputs of the default stop (the embedded
//! config: the paper's mixed runway, msd-nmpc, 5 ms).
//!
//! The stop is run once in closed loop and every stage's input of every step is recorded; each
//! benchmark then replays the whole sequence through a fresh stage object, in order, so its state
//! evolves as in the stop, and reports the mean time of one call over the stop (only the calls
//! are timed: building a fresh object when the sequence wraps is not). Criterion's samples go on
//! from where the last one stopped, so together they cover the whole stop, its low-speed end too.
//!
//! ```sh
//! cargo bench -p antiskid-bench            # all
//! cargo bench -p antiskid-bench -- nmpc    # the NMPC steps only
//! ```
//!
//! `cargo test --release -p antiskid-bench --benches` (in `.ci/run`) runs each benchmark once (criterion's test mode): a smoke test,
//! never a time.

use antiskid_config::{Config, ControllerName};
use antiskid_model::signals::{Estimate, RunwayEstimate, SensorSample};
use antiskid_model::{PlantState, WHEELS};
use antiskid_nmpc::nmpc::SqpMode;
use antiskid_pipeline::{ClosedLoop, Command, ControllerStage, Delivery, EstimatorStage, IdentifierStage, PlantStage};
use antiskid_plant::Plant;
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::time::{Duration, Instant};

/// Every stage's input at every step of one stop.
struct Recorded {
    samples: Vec<SensorSample>,
    estimates: Vec<Estimate>,
    runways: Vec<RunwayEstimate>,
    truths: Vec<PlantState>,
    torques: Vec<[f64; WHEELS]>,
}

fn record(cfg: &Config) -> Recorded {
    let mut lp = ClosedLoop::new(cfg);
    let mut r = Recorded {
        samples: Vec::new(),
        estimates: Vec::new(),
        runways: Vec::new(),
        truths: Vec::new(),
        torques: Vec::new(),
    };
    loop {
        let row = lp.step_observed(&mut |inputs, compute| {
            compute();
            r.samples.push(*inputs.sample);
            r.estimates.push(*inputs.estimate);
            r.runways.push(*inputs.runway);
            r.truths.push(*inputs.truth);
        });
        r.torques.push(row.torque_cmd);
        if row.last {
            return r;
        }
    }
}

/// Time `iters` calls of `call(state, k)` over the recorded steps `k = 0, 1, …`, going on from
/// where the last call left off (`cursor`: the stage object and its next step, kept across
/// criterion's samples, so that together they cover the whole stop, not only its first steps),
/// wrapping to a fresh `make()` at the end of the stop, outside the timing.
fn replay<S>(
    cursor: &mut Option<(S, usize)>,
    iters: u64,
    n: usize,
    make: &dyn Fn() -> S,
    call: &mut dyn FnMut(&mut S, usize),
) -> Duration {
    let mut total = Duration::ZERO;
    for _ in 0..iters {
        let (state, k) = cursor.get_or_insert_with(|| (make(), 0));
        if *k == n {
            *state = make();
            *k = 0;
        }
        let start = Instant::now();
        call(state, *k);
        total += start.elapsed();
        *k += 1;
    }
    total
}

fn stages(c: &mut Criterion) {
    let cfg = Config::embedded_default();
    let rec = record(&cfg);
    let n = rec.samples.len();

    let with = |name: ControllerName, mode: SqpMode| {
        let mut c = cfg.clone();
        c.controller.name = name;
        c.controller.nmpc.sqp = mode;
        c
    };
    let controllers = [
        ("nmpc_rti", with(ControllerName::MsdNmpc, SqpMode::Rti)),
        ("nmpc_converged", with(ControllerName::MsdNmpc, SqpMode::Converged)),
        ("oracle", with(ControllerName::Oracle, SqpMode::Rti)),
    ];
    let mut group = c.benchmark_group("stage");
    for (name, ccfg) in &controllers {
        group.bench_function(*name, |b| {
            let mut cursor = None;
            b.iter_custom(|iters| {
                replay(&mut cursor, iters, n, &|| ControllerStage::new(ccfg), &mut |s, k| {
                    black_box(s.command(
                        k as u64,
                        Some(&rec.estimates[k]),
                        Some(&rec.runways[k]),
                        Some(&rec.truths[k]),
                    ));
                })
            })
        });
    }
    // the QPs of the RTI stop: one wheel's problem per call, structured solver and clarabel
    let problems: Vec<antiskid_nmpc::dense::DenseQp> = {
        let mut nmpc = antiskid_pipeline::nmpc_of(&with(ControllerName::MsdNmpc, SqpMode::Rti));
        let mut out = Vec::new();
        for k in 0..rec.estimates.len() {
            nmpc.command(&rec.estimates[k], &rec.runways[k]);
            out.extend_from_slice(nmpc.last_problems());
        }
        out
    };
    let mut i = 0;
    group.bench_function("wheel_qp_structured", |b| {
        b.iter(|| {
            i = (i + 1) % problems.len();
            black_box(antiskid_nmpc::dense::solve(&problems[i]))
        })
    });
    group.bench_function("wheel_qp_clarabel", |b| {
        b.iter(|| {
            i = (i + 1) % problems.len();
            black_box(antiskid_nmpc::qp::Qp::clarabel_reference(&problems[i]))
        })
    });
    group.bench_function("estimator", |b| {
        let mut cursor = None;
        b.iter_custom(|iters| {
            replay(&mut cursor, iters, n, &|| EstimatorStage::new(&cfg), &mut |s, k| {
                black_box(s.update(k as u64, Some(&rec.samples[k])));
            })
        })
    });
    group.bench_function("identifier", |b| {
        let mut cursor = None;
        b.iter_custom(|iters| {
            replay(&mut cursor, iters, n, &|| IdentifierStage::new(&cfg, None), &mut |s, k| {
                black_box(s.update(k as u64, Some(&rec.estimates[k])));
            })
        })
    });
    group.bench_function("plant_step", |b| {
        let mut cursor = None;
        b.iter_custom(|iters| {
            replay(&mut cursor, iters, n, &|| Plant::new(cfg.plant_setup()), &mut |s, k| {
                black_box(s.step(&rec.torques[k]).expect("the recorded stop integrates"));
            })
        })
    });
    // the plant process's step (`PlantStage::sense` + `apply`: sensors, the brake unit's warm
    // estimator and identifier, the physics, the row) with the recorded commands, and the same
    // while its brake unit brakes with its own law (`services.fallback_law`, the MSD-NMPC: a stop
    // of its own, every command `Down`)
    group.bench_function("plant_stage", |b| {
        let mut cursor = None;
        b.iter_custom(|iters| {
            replay(&mut cursor, iters, n, &|| PlantStage::new(&cfg), &mut |s, k| {
                let step = s.sense().sample.step;
                black_box(s.apply(Delivery::Fresh(Command { step, torque_nm: rec.torques[k], ..Command::default() })));
            })
        })
    });
    let fallback_steps = {
        let mut s = PlantStage::new(&cfg);
        let mut n = 0;
        while {
            s.sense();
            n += 1;
            !s.apply(Delivery::Down).last
        } {}
        n
    };
    group.bench_function("plant_stage_fallback", |b| {
        let mut cursor = None;
        b.iter_custom(|iters| {
            replay(&mut cursor, iters, fallback_steps, &|| PlantStage::new(&cfg), &mut |s, _| {
                s.sense();
                black_box(s.apply(Delivery::Down));
            })
        })
    });
    // the whole single-process step (`antiskid simulate`'s loop): sense, estimate, identify,
    // command, apply and the trace row; 100 x real time at 5 ms is 50 µs per step
    group.bench_function("closed_loop_step", |b| {
        let mut cursor = None;
        b.iter_custom(|iters| {
            replay(&mut cursor, iters, n, &|| ClosedLoop::new(&cfg), &mut |s, _| {
                black_box(s.step());
            })
        })
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(3));
    targets = stages
}
criterion_main!(benches);
