//! MSD-NMPC (sections III.A, III.C, III.D) and slip-NMPC (the same with `α = 1`), solved by SQP.
//!
//! Each sample, per wheel, the controller predicts `ε = α λ + (1 − α) η̄` over `Np` samples with
//! the identified surface ([`crate::prediction`]), tracks the reference
//! `r = α λ_opt + (1 − α) η_opt` of that surface (`η_opt` from
//! [`antiskid_model::dynamics::optimal_eta`] at the current speed), penalises torque moves, and
//! keeps the slip under `λ_max` softly. The problem is nonlinear in the torques; it is solved
//! by sequential quadratic programming:
//!
//! 1. start from the shifted previous plan `U = [u(k|k−1), …, u(k+Nc−2|k−1), u(k+Nc−2|k−1)]`;
//! 2. linearise the prediction around `U` (exact sensitivities), solve the QP of [`crate::qp`]
//!    for the step, take the full step (clamped to `[0, T_max]`);
//! 3. real-time iteration (`sqp = "rti"`) stops after one QP; `sqp = "converged"` repeats until
//!    the largest torque step is below `sqp_tolerance_nm` or `sqp_max_iterations` is reached.
//!
//! A QP status other than `Solved`/`AlmostSolved` (or a non-finite solution) keeps the shifted
//! previous plan for this sample and is counted as a solver fallback. The torque returned is
//! always finite and in `[0, T_max]`.
//!
//! # Units of the move penalty
//!
//! The paper gives `S = 1`, `P = 2e-7` (tuned `2e-6`) and `κ = 1` but not the units of the torque
//! in `J2`. With ε dimensionless and the torque in N·m, a 1 kN·m move would cost `P·1e6 = 0.2`
//! while the sensitivity of ε to the torque is about 1e-5 per N·m, so closing a 0.01 error
//! costs ~1e-4 in `J1` against ~0.2 in `J2`: the controller would barely move and lock the
//! wheels at the first surface change. The torque in `J2` is therefore expressed in units of
//! `move_unit_nm` (config; the campaign sweeps it and the docs give the choice and its figures).

use crate::prediction::{Frozen, MAX_HORIZON, predict_wheel};
use crate::qp::{Qp, Weights, WheelData};
use antiskid_model::{AircraftParams, Pacejka, WHEELS};
use antiskid_shared_types::{Estimate, RunwayEstimate};
use serde::{Deserialize, Serialize};

/// How the SQP iterates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SqpMode {
    /// Real-time iteration: one QP per sample.
    Rti,
    /// Iterate to convergence.
    Converged,
}

/// NMPC settings (config section `[controller.nmpc]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NmpcConfig {
    pub np: usize,
    pub nc: usize,
    /// Tracking weight S of eq. (14).
    pub s: f64,
    /// Move weight P of eq. (15).
    pub p: f64,
    /// Slack weight κ of eq. (16).
    pub kappa: f64,
    /// Upper slip bound λ_max of eq. (17).
    pub slip_max: f64,
    /// Torque unit of the move penalty (N·m).
    pub move_unit_nm: f64,
    pub sqp: SqpMode,
    pub sqp_max_iterations: u32,
    pub sqp_tolerance_nm: f64,
    /// Sub-steps of the prediction per sample.
    pub prediction_substeps: usize,
    /// Objective scale handed to clarabel.
    pub cost_scale: f64,
}

impl Default for NmpcConfig {
    fn default() -> Self {
        Self {
            np: 3,
            nc: 3,
            s: 1.0,
            p: 2e-6,
            kappa: 1.0,
            slip_max: 0.13,
            move_unit_nm: 1000.0,
            sqp: SqpMode::Rti,
            sqp_max_iterations: 10,
            sqp_tolerance_nm: 1.0,
            prediction_substeps: 10,
            cost_scale: 1e4,
        }
    }
}

/// What one sample of the NMPC did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NmpcStep {
    pub torque: [f64; WHEELS],
    pub sqp_iterations: u32,
    pub qp_iterations: u32,
    /// The QP failed and the shifted previous plan was used.
    pub fallback: bool,
    /// Largest torque step of the last SQP iteration (N·m).
    pub last_step_nm: f64,
    pub slack: [f64; WHEELS],
}

/// The controller.
#[derive(Debug)]
pub struct Nmpc {
    cfg: NmpcConfig,
    p: AircraftParams,
    alpha: f64,
    dt: f64,
    weights: Weights,
    qp: Qp,
    plan: [[f64; MAX_HORIZON]; WHEELS],
    previous: [f64; WHEELS],
    data: [WheelData; WHEELS],
}

impl Nmpc {
    pub fn new(cfg: NmpcConfig, p: AircraftParams, max_torque_nm: f64, alpha: f64, dt: f64) -> Self {
        let weights = Weights {
            s: cfg.s,
            p: cfg.p,
            kappa: cfg.kappa,
            move_unit_nm: cfg.move_unit_nm,
            slip_max: cfg.slip_max,
            max_torque_nm,
            cost_scale: cfg.cost_scale,
        };
        let data = [WheelData::default(); WHEELS];
        let qp = Qp::new(cfg.np, cfg.nc, &data, &weights);
        Self { cfg, p, alpha, dt, weights, qp, plan: [[0.0; MAX_HORIZON]; WHEELS], previous: [0.0; WHEELS], data }
    }

    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// The reference `α λ_opt + (1 − α) η_opt` for a runway result.
    pub fn reference(&self, rw: &RunwayEstimate) -> f64 {
        self.alpha * rw.optimal_slip + (1.0 - self.alpha) * rw.eta_opt
    }

    fn linearise(&mut self, est: &Estimate, curve: &Pacejka, reference: f64, iterate: &[[f64; MAX_HORIZON]; WHEELS]) {
        let (np, nc) = (self.cfg.np, self.cfg.nc);
        let fz = Frozen::new(&self.p, curve, est.v_mps.max(0.5), &est.slip);
        for i in 0..WHEELS {
            let pred = predict_wheel(
                &self.p,
                curve,
                &fz,
                self.alpha,
                self.dt,
                self.cfg.prediction_substeps,
                est.slip[i],
                &iterate[i][..nc],
                np,
            );
            let d = &mut self.data[i];
            d.deps = pred.deps;
            d.dslip = pred.dslip;
            d.eps = pred.eps;
            d.slip = pred.slip;
            d.iterate = iterate[i];
            d.previous = self.previous[i];
            d.reference = reference;
        }
    }

    /// One sample: estimate and runway result in, torques out.
    pub fn command(&mut self, est: &Estimate, rw: &RunwayEstimate) -> NmpcStep {
        let nc = self.cfg.nc;
        let tmax = self.weights.max_torque_nm;
        let curve = Pacejka { theta1: rw.theta[0], theta2: rw.theta[1], theta3: rw.theta[2] };
        let reference = self.reference(rw);
        // shifted previous plan
        let mut iterate = [[0.0; MAX_HORIZON]; WHEELS];
        for i in 0..WHEELS {
            for j in 0..nc {
                iterate[i][j] = self.plan[i][(j + 1).min(nc - 1)];
            }
        }
        let shifted = iterate;
        let max_iter = match self.cfg.sqp {
            SqpMode::Rti => 1,
            SqpMode::Converged => self.cfg.sqp_max_iterations.max(1),
        };
        let mut out = NmpcStep::default();
        for _ in 0..max_iter {
            self.linearise(est, &curve, reference, &iterate);
            let res = self.qp.solve(&self.data, &self.weights);
            out.sqp_iterations += 1;
            out.qp_iterations += res.iterations;
            if !res.ok {
                out.fallback = true;
                iterate = shifted;
                break;
            }
            let mut largest = 0.0_f64;
            for i in 0..WHEELS {
                for j in 0..nc {
                    let new = (iterate[i][j] + self.qp.step_nm[i][j]).clamp(0.0, tmax);
                    largest = largest.max((new - iterate[i][j]).abs());
                    iterate[i][j] = new;
                }
            }
            out.slack = self.qp.slack;
            out.last_step_nm = largest;
            if largest < self.cfg.sqp_tolerance_nm {
                break;
            }
        }
        for i in 0..WHEELS {
            let t = iterate[i][0];
            out.torque[i] = if t.is_finite() { t.clamp(0.0, tmax) } else { self.previous[i] };
        }
        self.plan = iterate;
        self.previous = out.torque;
        out
    }
}

