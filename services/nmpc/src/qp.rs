//! The QP of one SQP iteration (eqs. 14–17), in clarabel's form, built once with a fixed
//! sparsity pattern and updated in place.
//!
//! Per wheel `i` the decision variables are the scaled torque steps
//! `x_j = (T_j − U_j) / T_max`, `j = 0..Nc−1`, around the current SQP iterate `U`, and the
//! slack `s ≥ 0` of the soft slip bound. With the linearised prediction
//! `ε ≈ c + G_ε T_max x`, `λ ≈ ℓ + G_λ T_max x` the cost is
//!
//! ```text
//! J = S Σ_j (ε_j − r)²  +  P Σ_j (ΔT_j / u)²  +  κ s²          (14)–(16)
//! ΔT_0 = T_0 − T_prev,  ΔT_j = T_j − T_{j−1}
//! ```
//!
//! where `u` is the torque unit of the move penalty (`move_unit_nm`, see [`crate::nmpc`]), and
//! the constraints (17) are, as rows `A x ≤ b` of one nonnegative cone,
//!
//! ```text
//! x_j ≤ (T_max − U_j)/T_max,   −x_j ≤ U_j/T_max                    (0 ≤ T ≤ T_max)
//! G_λ T_max x − s ≤ λ_max − ℓ,   −G_λ T_max x − s ≤ ℓ,   −s ≤ 0     (−s ≤ λ ≤ λ_max + s)
//! ```
//!
//! The objective handed to clarabel is `cost_scale · J` (O(1) values), `P` as its upper
//! triangle. Why the scaling: in N·m the Hessian diagonal spans about 14 orders of magnitude
//! (1e-6 for the torque, 2e8 for the slack), more than clarabel's Ruiz equilibration (clipped to
//! [1e-4, 1e4]) absorbs; measured on recorded per-wheel QPs before this layout was chosen, 34 of
//! 40 000 then hit the iteration limit with torques up to 35 kN·m off, and none did with the
//! torque scaled by `T_max` (11–14 iterations). Offsetting by the iterate makes the optimal
//! objective close to 0, so the relative gap test buys more absolute accuracy (torque error p99
//! 1.4 → 0.26 N·m). The pattern is structural: every entry that can be non-zero is stored even
//! when its value is 0 (clarabel's `CscMatrix::from` would drop zeros, and `update_P/q/A/b`
//! need the same pattern every step).

use crate::prediction::MAX_HORIZON;
use antiskid_model::WHEELS;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};

/// One wheel's linearised problem.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WheelData {
    /// ∂ε(k+j)/∂T(k+l) and ∂λ(k+j)/∂T(k+l) (N·m⁻¹).
    pub deps: [[f64; MAX_HORIZON]; MAX_HORIZON],
    pub dslip: [[f64; MAX_HORIZON]; MAX_HORIZON],
    /// ε and λ predicted with the iterate.
    pub eps: [f64; MAX_HORIZON],
    pub slip: [f64; MAX_HORIZON],
    /// The iterate U (N·m).
    pub iterate: [f64; MAX_HORIZON],
    /// Torque applied over the last sample (N·m).
    pub previous: f64,
    /// Reference r of ε.
    pub reference: f64,
}

/// Weights and limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    pub s: f64,
    pub p: f64,
    pub kappa: f64,
    pub move_unit_nm: f64,
    pub slip_max: f64,
    pub max_torque_nm: f64,
    pub cost_scale: f64,
}

/// Outcome of one QP.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QpResult {
    /// Solved or AlmostSolved.
    pub ok: bool,
    pub status: SolverStatus,
    pub iterations: u32,
}

/// The reusable QP.
pub struct Qp {
    np: usize,
    nc: usize,
    solver: DefaultSolver<f64>,
    p_nz: Vec<f64>,
    q: Vec<f64>,
    a_nz: Vec<f64>,
    b: Vec<f64>,
    /// Solution: torque steps (N·m) and slacks per wheel.
    pub step_nm: [[f64; MAX_HORIZON]; WHEELS],
    pub slack: [f64; WHEELS],
}

impl std::fmt::Debug for Qp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Qp").field("np", &self.np).field("nc", &self.nc).finish_non_exhaustive()
    }
}

/// The solver settings measured in the clarabel notes (§4, "R1").
pub fn settings() -> DefaultSettings<f64> {
    DefaultSettings {
        verbose: false,
        max_iter: 50,
        presolve_enable: false,
        iterative_refinement_enable: false,
        equilibrate_max_iter: 3,
        tol_gap_abs: 1e-9,
        tol_gap_rel: 1e-9,
        tol_feas: 1e-9,
        ..DefaultSettings::default()
    }
}

impl Qp {
    fn vars(nc: usize) -> usize {
        nc + 1
    }

    fn rows(np: usize, nc: usize) -> usize {
        2 * nc + 2 * np + 1
    }

    /// Fill the value arrays (in pattern order) and, when `pattern` is given, the pattern
    /// (`P` column starts and rows, `A` column starts and rows).
    #[allow(clippy::too_many_arguments, clippy::type_complexity)]
    fn fill(
        np: usize,
        nc: usize,
        wheels: &[WheelData; WHEELS],
        w: &Weights,
        p_nz: &mut [f64],
        q: &mut [f64],
        a_nz: &mut [f64],
        b: &mut [f64],
        mut pattern: Option<(&mut Vec<usize>, &mut Vec<usize>, &mut Vec<usize>, &mut Vec<usize>)>,
    ) {
        let tmax = w.max_torque_nm;
        let cs = w.cost_scale;
        let (mut ip, mut ia) = (0usize, 0usize);
        for (wi, d) in wheels.iter().enumerate() {
            let v0 = wi * Self::vars(nc);
            let r0 = wi * Self::rows(np, nc);
            // cost: H = 2cs(S GxᵀGx + P DxᵀDx), f = 2cs(S Gxᵀ(c − r) + P Dxᵀ d)
            let gx = |k: usize, j: usize| d.deps[k][j] * tmax;
            let dx_scale = tmax / w.move_unit_nm;
            // D: row 0 = e0, row j = e_j − e_{j−1}; (DᵀD)_{lj}
            let dtd = |l: usize, j: usize| -> f64 {
                let diag = if l == j { if j + 1 < nc { 2.0 } else { 1.0 } } else { 0.0 };
                let off = if l + 1 == j || j + 1 == l { -1.0 } else { 0.0 };
                diag + off
            };
            let mut moves = [0.0; MAX_HORIZON];
            moves[0] = (d.iterate[0] - d.previous) / w.move_unit_nm;
            for j in 1..nc {
                moves[j] = (d.iterate[j] - d.iterate[j - 1]) / w.move_unit_nm;
            }
            for j in 0..nc {
                for l in 0..=j {
                    let mut h = 0.0;
                    for k in 0..np {
                        h += w.s * gx(k, l) * gx(k, j);
                    }
                    h += w.p * dx_scale * dx_scale * dtd(l, j);
                    p_nz[ip] = 2.0 * cs * h;
                    ip += 1;
                    if let Some((_, pr, _, _)) = pattern.as_mut() {
                        pr.push(v0 + l);
                    }
                }
                if let Some((pc, pr, _, _)) = pattern.as_mut() {
                    pc.push(pr.len());
                }
                let mut f = 0.0;
                for k in 0..np {
                    f += w.s * gx(k, j) * (d.eps[k] - d.reference);
                }
                // (Dᵀ m)_j = m_j − m_{j+1}
                let dm = moves[j] - if j + 1 < nc { moves[j + 1] } else { 0.0 };
                f += w.p * dx_scale * dm;
                q[v0 + j] = 2.0 * cs * f;
                // constraints of column j
                let entries = [(r0 + j, 1.0), (r0 + nc + j, -1.0)];
                for (row, val) in entries {
                    a_nz[ia] = val;
                    ia += 1;
                    if let Some((_, _, _, ar)) = pattern.as_mut() {
                        ar.push(row);
                    }
                }
                for k in j..np {
                    a_nz[ia] = d.dslip[k][j] * tmax;
                    ia += 1;
                    if let Some((_, _, _, ar)) = pattern.as_mut() {
                        ar.push(r0 + 2 * nc + k);
                    }
                }
                for k in j..np {
                    a_nz[ia] = -d.dslip[k][j] * tmax;
                    ia += 1;
                    if let Some((_, _, _, ar)) = pattern.as_mut() {
                        ar.push(r0 + 2 * nc + np + k);
                    }
                }
                if let Some((_, _, ac, ar)) = pattern.as_mut() {
                    ac.push(ar.len());
                }
                b[r0 + j] = (tmax - d.iterate[j]) / tmax;
                b[r0 + nc + j] = d.iterate[j] / tmax;
            }
            // slack column
            p_nz[ip] = 2.0 * cs * w.kappa;
            ip += 1;
            q[v0 + nc] = 0.0;
            if let Some((pc, pr, _, _)) = pattern.as_mut() {
                pr.push(v0 + nc);
                pc.push(pr.len());
            }
            for row in (2 * nc)..(2 * nc + 2 * np + 1) {
                a_nz[ia] = -1.0;
                ia += 1;
                if let Some((_, _, _, ar)) = pattern.as_mut() {
                    ar.push(r0 + row);
                }
            }
            if let Some((_, _, ac, ar)) = pattern.as_mut() {
                ac.push(ar.len());
            }
            for k in 0..np {
                b[r0 + 2 * nc + k] = w.slip_max - d.slip[k];
                b[r0 + 2 * nc + np + k] = d.slip[k];
            }
            b[r0 + 2 * nc + 2 * np] = 0.0;
        }
        debug_assert_eq!(ip, p_nz.len());
        debug_assert_eq!(ia, a_nz.len());
    }

    fn sizes(np: usize, nc: usize) -> (usize, usize, usize, usize) {
        let p_nz = WHEELS * (nc * (nc + 1) / 2 + 1);
        let col_a: usize = (0..nc).map(|j| 2 + 2 * (np - j)).sum::<usize>() + (2 * np + 1);
        (WHEELS * Self::vars(nc), WHEELS * Self::rows(np, nc), p_nz, WHEELS * col_a)
    }

    /// Build the QP and its solver for horizons `np ≥ nc ≥ 1` (≤ [`MAX_HORIZON`]).
    pub fn new(np: usize, nc: usize, wheels: &[WheelData; WHEELS], w: &Weights) -> Self {
        assert!(nc >= 1 && np >= nc && np <= MAX_HORIZON, "horizons out of range");
        let (n, m, np_nz, na_nz) = Self::sizes(np, nc);
        let (mut p_nz, mut q, mut a_nz, mut b) = (vec![0.0; np_nz], vec![0.0; n], vec![0.0; na_nz], vec![0.0; m]);
        let (mut pc, mut pr, mut ac, mut ar) = (vec![0usize], Vec::new(), vec![0usize], Vec::new());
        Self::fill(np, nc, wheels, w, &mut p_nz, &mut q, &mut a_nz, &mut b, Some((&mut pc, &mut pr, &mut ac, &mut ar)));
        let pm = CscMatrix::new(n, n, pc, pr, p_nz.clone());
        let am = CscMatrix::new(m, n, ac, ar, a_nz.clone());
        let cones = [NonnegativeConeT(m)];
        let solver = DefaultSolver::new(&pm, &q, &am, &b, &cones, settings()).expect("QP dimensions are consistent");
        assert!(solver.is_data_update_allowed(), "clarabel refuses in-place updates");
        Self { np, nc, solver, p_nz, q, a_nz, b, step_nm: [[0.0; MAX_HORIZON]; WHEELS], slack: [0.0; WHEELS] }
    }

    /// Update the data in place and solve.
    pub fn solve(&mut self, wheels: &[WheelData; WHEELS], w: &Weights) -> QpResult {
        Self::fill(self.np, self.nc, wheels, w, &mut self.p_nz, &mut self.q, &mut self.a_nz, &mut self.b, None);
        let ok_update = self.solver.update_P(&self.p_nz).is_ok()
            && self.solver.update_q(&self.q).is_ok()
            && self.solver.update_A(&self.a_nz).is_ok()
            && self.solver.update_b(&self.b).is_ok();
        if !ok_update {
            return QpResult { ok: false, status: SolverStatus::Unsolved, iterations: 0 };
        }
        self.solver.solve();
        let sol = &self.solver.solution;
        let ok = matches!(sol.status, SolverStatus::Solved | SolverStatus::AlmostSolved)
            && sol.x.iter().all(|x| x.is_finite());
        if ok {
            for wi in 0..WHEELS {
                let v0 = wi * Self::vars(self.nc);
                for j in 0..self.nc {
                    self.step_nm[wi][j] = sol.x[v0 + j] * w.max_torque_nm;
                }
                self.slack[wi] = sol.x[v0 + self.nc].max(0.0);
            }
        }
        QpResult { ok, status: sol.status, iterations: sol.iterations }
    }
}
