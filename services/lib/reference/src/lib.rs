//! Reference controllers that bound what any anti-skid law can do (pure).
//!
//! - [`Oracle`]: knows the true state and the true surface, and for each wheel finds the torque
//!   which, held over the next control period, puts that wheel's slip exactly on the optimal slip
//!   of the surface under it at the next sample. It looks ahead with the plant's own integrator
//!   ([`PlantSetup::predict`]), so it is the best any controller sampling at the same period can do:
//!   its stopping distance is the yardstick every other run is compared with. It is
//!   clairvoyant about the runway: a change of surface inside the next period is in its
//!   look-ahead before any sensor could show it.
//! - [`CausalOracle`]: the same search on the true state, but the surface is learnt one control
//!   period late: at sample `k` it believes the surface that was under the wheels at sample
//!   `k − 1`, and looks ahead as if the runway went on with it. At the first sample there is no
//!   sample before, and free-rolling wheels carry no friction that any sensor could measure: it
//!   believes the surface a real controller starts from (`identifier.initial_surface`). That is what a controller with
//!   perfect sensors can do at this period, so its stop (`reference_*` in every summary) is the
//!   achievable target, and lock events beyond its own are avoidable.
//!
//! Both look ahead with the plant's own integrator, so a configured valve lag (the actuator
//! state, `brake.actuator_time_constant_s`) is in their one-period prediction.
//! - [`ConstantTorque`]: the "no anti-skid" case. One torque for the whole stop, the one that
//!   holds the dry surface's optimal slip at the start of braking (below).
//!
//! # The constant torque
//!
//! Holding slip `λ*` constant means `ω = (1 − λ*) v / r`, so `ω̇ = (1 − λ*) v̇ / r`, and eq. (1a)
//! gives `T = r μ(λ*) N_i − J (1 − λ*) v̇ / r`, with the loads and `v̇` of eq. (1) evaluated at
//! `v0`, all wheels at `λ*` (so `μ̄ = μ_max`). As the aircraft slows, lift fades and the main
//! wheels carry more load, so on dry this torque leaves the slip below the optimum; on a wetter
//! surface it exceeds what the tyre can transmit and the wheels lock.
//!
//! # The oracle's search
//!
//! Slip at the next sample grows monotonically with a wheel's own torque, and the wheels are
//! only weakly coupled (through the body speed and the load transfer). Each wheel keeps a
//! bracket `[lo, hi]` (initially `[0, T_max]`) and takes secant steps inside it, bisection when
//! a secant step leaves it; the four wheels are updated together, one look-ahead per
//! iteration, until every slip is within [`Oracle::TOLERANCE`] of its target (or the bracket
//! closes at a limit, e.g. when even `T_max` cannot reach the target). A secant step that does
//! not halve the error is replaced by bisection (the slip's response has kinks, below), and a
//! search that has not converged after [`Oracle::MAX_ITERATIONS`] look-aheads returns, for a
//! wheel still above its target, the largest torque known to undershoot.
//!
//! # With a valve lag
//!
//! With a first-order valve lag `τ` the torque reached at the next sample cannot be taken back
//! at once: released then (command 0), it decays as `e^{−t/τ}`, and the slip goes on rising
//! meanwhile. At low speed, where the slip responds to a torque excess within a period, the
//! wheel can be carried past the friction peak and lock though the slip at the next sample is
//! on target (20 ms lag, an early-peak curve at 3 m/s: 40 lock events, 64.7 % efficiency, when
//! the search planned the next sample only). So the search also bounds each wheel's slip along
//! that release: from the look-ahead's end it predicts, period by period with command 0, at
//! most `ceil(3 τ / period)` periods and while the slip still rises, and counts a torque as too
//! high when that slip exceeds the optimum by more than a tenth of it (`RELEASE_MARGIN`; the
//! friction curve is flat there, and the release brings the slip back below). The target is the
//! larger excess of the two, so without a lag the bound changes nothing; with one the same case stops
//! with no lock at 97.4 %, and the test
//! `closed_loop::the_causal_reference_is_no_worse_than_an_independent_one_at_any_speed`
//! checks it against an independent implementation with and without a lag.
#![forbid(unsafe_code)]

use antiskid_model::PlantState;
use antiskid_model::dynamics::{loads, slip};
use antiskid_model::{Runway, Surface, WHEELS};
use antiskid_plant::PlantSetup;

/// The oracle controller.
#[derive(Clone, Debug, Default)]
pub struct Oracle {
    previous: [f64; WHEELS],
    /// Look-aheads used by the last command.
    pub last_iterations: u32,
}

impl Oracle {
    /// Slip tolerance of the search.
    pub const TOLERANCE: f64 = 1e-7;
    /// Look-aheads a search may take.
    pub const MAX_ITERATIONS: u32 = 60;

    pub fn new() -> Self {
        Self::default()
    }

    /// The torques for the next period from the true `state` of the plant `setup`.
    pub fn command(&mut self, setup: &PlantSetup, state: &PlantState) -> [f64; WHEELS] {
        let (torque, iterations) = search(setup, state, self.previous);
        self.last_iterations = iterations;
        self.previous = torque;
        torque
    }
}

/// The torque per wheel which, held over the next period of `setup` from `state`, puts each
/// wheel's slip on the optimal slip of the surface the look-ahead ends on (module docs), from
/// the guess `start`; and the look-aheads it took.
fn search(setup: &PlantSetup, state: &PlantState, start: [f64; WHEELS]) -> ([f64; WHEELS], u32) {
    let tmax = setup.brake.max_torque_nm;
    let r = setup.aircraft.wheel_radius_m;
    let mut lo = [0.0; WHEELS];
    let mut hi = [tmax; WHEELS];
    let mut torque = start;
    let mut last: Option<([f64; WHEELS], [f64; WHEELS])> = None;
    let mut iterations = 0;
    for _ in 0..Oracle::MAX_ITERATIONS {
        iterations += 1;
        // a look-ahead the integrator cannot do: keep the last torque tried
        let Ok(next) = setup.predict(state, &torque) else { break };
        // with a valve lag, how far the slip goes on rising if the brake is released at the
        // next sample (the torque decays with the lag): a bound on this period's torque too
        let beyond = overshoot_if_released(setup, &next);
        let mut err = [0.0; WHEELS];
        let mut done = true;
        for i in 0..WHEELS {
            let optimal = setup.runway.surface_of(next.segment, i).optimal_slip;
            err[i] = slip(next.v, next.omega[i], r) - optimal;
            err[i] = err[i].max(beyond[i] - RELEASE_MARGIN * optimal);
            if err[i] > 0.0 {
                hi[i] = torque[i];
            } else {
                lo[i] = torque[i];
            }
            let closed_at_limit = (err[i] > 0.0 && torque[i] <= 0.0) || (err[i] < 0.0 && torque[i] >= tmax);
            if err[i].abs() > Oracle::TOLERANCE && !closed_at_limit && hi[i] - lo[i] > 1e-9 {
                done = false;
            }
        }
        if done {
            break;
        }
        if iterations == Oracle::MAX_ITERATIONS {
            // not converged: the last torque tried where it undershoots, else the largest
            // torque known to undershoot
            for i in 0..WHEELS {
                if err[i] > Oracle::TOLERANCE {
                    torque[i] = lo[i];
                }
            }
            break;
        }
        let mut new = torque;
        for i in 0..WHEELS {
            let secant = match last {
                // a secant step that did not halve the error (the slip's response has a kink,
                // e.g. where the wheel would run away after a release): bisect instead
                Some((_, e_prev)) if err[i].abs() > 0.5 * e_prev[i].abs() => f64::NAN,
                Some((t_prev, e_prev)) if (err[i] - e_prev[i]).abs() > 1e-15 => {
                    torque[i] - err[i] * (torque[i] - t_prev[i]) / (err[i] - e_prev[i])
                }
                // first iteration: a slope of ~3e-6 slip per N·m (high speed, dry) as a guess
                _ => torque[i] - err[i] / 3e-6,
            };
            new[i] = if secant > lo[i] && secant < hi[i] { secant } else { 0.5 * (lo[i] + hi[i]) };
        }
        last = Some((torque, err));
        torque = new;
    }
    (torque, iterations)
}

/// How far past the optimal slip, as a share of it, the slip may go after a release at the next
/// sample (module docs, "With a valve lag").
const RELEASE_MARGIN: f64 = 0.1;

/// With a valve lag `τ`: from the look-ahead's end `next`, each wheel's largest slip above the
/// optimal slip while the brake is released (the command 0, the torque decaying with the lag),
/// period by period until every wheel's slip falls, for at most `3 τ` (module docs, "With a
/// valve lag"); `-inf` without a lag or where the integrator cannot follow.
fn overshoot_if_released(setup: &PlantSetup, next: &PlantState) -> [f64; WHEELS] {
    let mut worst = [f64::NEG_INFINITY; WHEELS];
    let lag = setup.brake.actuator_time_constant_s;
    if lag <= 0.0 {
        return worst;
    }
    let r = setup.aircraft.wheel_radius_m;
    let periods = (3.0 * lag / setup.control_period_s).ceil() as u32;
    let (mut state, mut rising) = (*next, [true; WHEELS]);
    let mut last: [f64; WHEELS] = core::array::from_fn(|i| slip(next.v, next.omega[i], r));
    for _ in 0..periods {
        let Ok(after) = setup.predict(&state, &[0.0; WHEELS]) else { break };
        for i in 0..WHEELS {
            let now = slip(after.v, after.omega[i], r);
            rising[i] &= now > last[i];
            if rising[i] {
                worst[i] = worst[i].max(now - setup.runway.surface_of(after.segment, i).optimal_slip);
            }
            last[i] = now;
        }
        if !rising.iter().any(|&up| up) {
            break;
        }
        state = after;
    }
    worst
}

/// The causal reference: the oracle's search with the surface learnt one period late.
#[derive(Clone, Debug)]
pub struct CausalOracle {
    /// The setup the look-ahead believes: the runway of one segment, under each wheel the
    /// surface of the previous sample (set in place, so a command allocates nothing).
    believed: PlantSetup,
    /// The surface under each wheel at the previous sample (before the first: the one assumed).
    known: [usize; WHEELS],
    previous: [f64; WHEELS],
    /// Look-aheads used by the last command.
    pub last_iterations: u32,
}

impl CausalOracle {
    /// `initial`: the surface (an index into the runway's surfaces) believed at the first sample.
    pub fn new(setup: &PlantSetup, initial: usize) -> Self {
        let believed = PlantSetup { runway: Runway::uniform(setup.runway.surfaces.clone(), 0), ..setup.clone() };
        Self { believed, known: [initial; WHEELS], previous: [0.0; WHEELS], last_iterations: 0 }
    }

    /// The surface under each wheel the oracle plans the next period with.
    pub fn believed_surfaces(&self) -> [usize; WHEELS] {
        self.known
    }

    /// The torques for the next period from the true `state` of the plant `setup`, planned on
    /// the surfaces of the previous sample (at the first sample: the initial one).
    pub fn command(&mut self, setup: &PlantSetup, state: &PlantState) -> [f64; WHEELS] {
        let now = setup.wheel_surfaces(state);
        self.believed.runway.segments[0].surfaces = self.known;
        self.known = now;
        // the believed runway has one segment
        let believed_state = PlantState { segment: 0, ..*state };
        let (torque, iterations) = search(&self.believed, &believed_state, self.previous);
        self.last_iterations = iterations;
        self.previous = torque;
        torque
    }
}

/// The constant-torque ("no anti-skid") controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConstantTorque {
    pub torque: f64,
}

impl ConstantTorque {
    /// The torque that holds `surface`'s optimal slip at the start of braking (module docs).
    pub fn holding_optimal_slip(s: &PlantSetup, surface: &Surface) -> Self {
        let p = &s.aircraft;
        let v0 = s.initial_speed_mps;
        let lam = surface.optimal_slip;
        let mu = surface.peak_mu;
        let l = loads(p, v0, mu);
        let v_dot =
            (-mu * 4.0 * l.wheel - p.mu_front * l.front + p.residual_thrust_n - p.drag_coeff * v0 * v0) / p.mass_kg;
        let torque = p.wheel_radius_m * mu * l.wheel - p.wheel_inertia_kgm2 * (1.0 - lam) * v_dot / p.wheel_radius_m;
        Self { torque: torque.clamp(0.0, s.brake.max_torque_nm) }
    }

    pub fn command(&self) -> [f64; WHEELS] {
        [self.torque; WHEELS]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use antiskid_model::Runway;
    use antiskid_plant::Plant;

    fn plant(runway: Runway) -> Plant {
        Plant::new(PlantSetup::paper(runway, 72.0))
    }

    #[test]
    fn oracle_lands_every_wheel_on_the_optimal_slip() {
        let mut p = plant(Runway::paper_mixed());
        let mut oracle = Oracle::new();
        let mut max_iter = 0;
        for k in 0..2200 {
            let cmd = oracle.command(p.setup(), p.state());
            max_iter = max_iter.max(oracle.last_iterations);
            assert!(cmd.iter().all(|t| t.is_finite() && *t >= 0.0 && *t <= 138_000.0));
            p.step(&cmd).expect("the period integrates");
            let t = p.truth();
            let ops = p.true_optimal_slip();
            for (l, o) in t.slip.iter().zip(ops) {
                assert!((l - o).abs() < 1e-6, "step {k}: slip {l} vs {o}");
            }
        }
        assert!(max_iter < 30, "{max_iter}");
    }

    #[test]
    fn the_causal_oracle_is_the_oracle_where_the_surface_does_not_change() {
        let mut a = plant(Runway::uniform(Surface::paper_set(), 1));
        let mut b = a.clone();
        let (mut oracle, mut causal) = (Oracle::new(), CausalOracle::new(a.setup(), 1));
        for k in 0..400 {
            let (ca, cb) = (oracle.command(a.setup(), a.state()), causal.command(b.setup(), b.state()));
            assert_eq!(ca, cb, "step {k}");
            a.step(&ca).unwrap();
            b.step(&cb).unwrap();
        }
    }

    /// Dry until 1 s, then ice (under every wheel, or under the right gear only): the causal
    /// oracle plans each period on the surfaces of the sample before, and is back on the new
    /// optimum a few periods after the change; a wheel whose surface did not change stays on its
    /// optimum within 0.02 (the wheels are coupled through the body).
    #[test]
    fn the_causal_oracle_learns_a_change_one_period_late() {
        use antiskid_model::{Segment, SegmentEnd};
        for after in [[2; 4], [0, 0, 2, 2]] {
            let runway = Runway {
                surfaces: Surface::paper_set(),
                segments: vec![
                    Segment::uniform(0, Some(SegmentEnd::Time(1.0))),
                    Segment { surfaces: after, end: None },
                ],
            };
            let mut p = plant(runway);
            let mut causal = CausalOracle::new(p.setup(), 0);
            let mut before = p.true_surfaces();
            let mut changed_at = None;
            for k in 0..400 {
                let now = p.true_surfaces();
                let cmd = causal.command(p.setup(), p.state());
                assert_eq!(causal.believed_surfaces(), now);
                p.step(&cmd).unwrap();
                let (slip, ops) = (p.truth().slip, p.true_optimal_slip());
                // (while the other gear overshoots and recovers its wheels' coupling through the
                // body's deceleration and the loads moves these a little)
                let tol = 0.02;
                for i in (0..WHEELS).filter(|&i| after[i] == 0) {
                    assert!((slip[i] - ops[i]).abs() < tol, "{after:?} step {k} wheel {i}: {slip:?}");
                }
                if now != before {
                    // it planned with the surface of the previous sample: the dry torque on ice
                    // overshoots the ice optimum after this period
                    changed_at = Some(k);
                    assert!(slip[3] > ops[3] + 0.01, "{slip:?}");
                }
                before = now;
                if changed_at.is_some_and(|c| k >= c + 20) {
                    assert!((0..WHEELS).all(|i| (slip[i] - ops[i]).abs() < 1e-6), "step {k}: {slip:?}");
                }
            }
            assert!(changed_at.is_some_and(|k| (199..=201).contains(&k)), "{changed_at:?}");
        }
    }

    /// At the first sample the causal oracle cannot know the surface: it plans on the initial
    /// one (ice), and from the second sample on the surface under the wheels (dry).
    #[test]
    fn the_causal_oracle_starts_on_the_initial_surface() {
        let mut p = plant(Runway::uniform(Surface::paper_set(), 0));
        let mut causal = CausalOracle::new(p.setup(), 2);
        let first = causal.command(p.setup(), p.state());
        let mut on_ice = plant(Runway::uniform(Surface::paper_set(), 2));
        assert_eq!(first, CausalOracle::new(on_ice.setup(), 2).command(on_ice.setup(), on_ice.state()));
        p.step(&first).unwrap();
        on_ice.step(&first).unwrap();
        assert_eq!(causal.believed_surfaces(), [0; WHEELS]);
        // the ice torque leaves the dry wheel below its optimum; the next period lands on it
        assert!(p.truth().slip[0] < p.true_optimal_slip()[0] - 0.05, "{:?}", p.truth().slip);
        let second = causal.command(p.setup(), p.state());
        p.step(&second).unwrap();
        assert!((p.truth().slip[0] - p.true_optimal_slip()[0]).abs() < 1e-6, "{:?}", p.truth().slip);
    }

    #[test]
    fn constant_torque_holds_dry_optimal_slip_at_the_start() {
        let dry = Surface::paper_set().remove(0);
        let mut p = plant(Runway::uniform(Surface::paper_set(), 0));
        let c = ConstantTorque::holding_optimal_slip(p.setup(), &dry);
        // a few periods to build the slip, then it sits at OPS within the transient
        for _ in 0..40 {
            p.step(&c.command()).expect("the period integrates");
        }
        let lam = p.truth().slip[0];
        assert!((lam - dry.optimal_slip).abs() < 0.01, "slip {lam} vs {}", dry.optimal_slip);
        assert!(c.torque > 5000.0 && c.torque < 15000.0, "{}", c.torque);
    }
}
