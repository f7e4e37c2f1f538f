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

use crate::dense::{DenseQp, DenseSolution, MAX_ROWS, MAX_VARS};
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
    /// The wheel's slip bound λ_max at this sample (`slip_max` of the config, or above it: the
    /// NMPC's module docs).
    pub slip_max: f64,
}

/// Weights and limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    pub s: f64,
    pub p: f64,
    pub kappa: f64,
    pub move_unit_nm: f64,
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
    /// The structured solver's check failed and clarabel solved the problem.
    pub checked_fallback: bool,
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
    /// The wheels' problems of the last solve.
    blocks: [DenseQp; WHEELS],
    /// Each wheel's active set of its last structured solution (the next guess).
    active: [[bool; MAX_ROWS]; WHEELS],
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

impl WheelData {
    /// This wheel's QP in dense form (the module docs' `x`, cost and rows, in the order
    /// upper torque bounds, lower torque bounds, upper slip rows, lower slip rows, `−s ≤ 0`).
    pub fn dense(&self, np: usize, nc: usize, w: &Weights) -> DenseQp {
        let d = self;
        let tmax = w.max_torque_nm;
        let cs = w.cost_scale;
        let mut qp = DenseQp { n: Qp::vars(nc), m: Qp::rows(np, nc), ..DenseQp::default() };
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
                qp.h[l][j] = 2.0 * cs * h;
                qp.h[j][l] = qp.h[l][j];
            }
            let mut f = 0.0;
            for k in 0..np {
                f += w.s * gx(k, j) * (d.eps[k] - d.reference);
            }
            // (Dᵀ m)_j = m_j − m_{j+1}
            let dm = moves[j] - if j + 1 < nc { moves[j + 1] } else { 0.0 };
            f += w.p * dx_scale * dm;
            qp.f[j] = 2.0 * cs * f;
            qp.a[j][j] = 1.0;
            qp.a[nc + j][j] = -1.0;
            for k in j..np {
                qp.a[2 * nc + k][j] = d.dslip[k][j] * tmax;
                qp.a[2 * nc + np + k][j] = -d.dslip[k][j] * tmax;
            }
            qp.b[j] = (tmax - d.iterate[j]) / tmax;
            qp.b[nc + j] = d.iterate[j] / tmax;
        }
        // the slack
        qp.h[nc][nc] = 2.0 * cs * w.kappa;
        qp.f[nc] = 0.0;
        for row in (2 * nc)..(2 * nc + 2 * np + 1) {
            qp.a[row][nc] = -1.0;
        }
        for k in 0..np {
            qp.b[2 * nc + k] = d.slip_max - d.slip[k];
            qp.b[2 * nc + np + k] = d.slip[k];
        }
        qp.b[2 * nc + 2 * np] = 0.0;
        qp
    }
}

impl Qp {
    fn vars(nc: usize) -> usize {
        nc + 1
    }

    fn rows(np: usize, nc: usize) -> usize {
        2 * nc + 2 * np + 1
    }

    /// Pack the wheels' dense blocks into clarabel's arrays (in pattern order) and, when
    /// `pattern` is given, the pattern (`P` column starts and rows, `A` column starts and rows).
    /// Every entry that can be non-zero is stored, zero or not.
    #[allow(clippy::type_complexity, clippy::too_many_arguments)]
    fn pack(
        np: usize,
        nc: usize,
        blocks: &[DenseQp; WHEELS],
        p_nz: &mut [f64],
        q: &mut [f64],
        a_nz: &mut [f64],
        b: &mut [f64],
        mut pattern: Option<(&mut Vec<usize>, &mut Vec<usize>, &mut Vec<usize>, &mut Vec<usize>)>,
    ) {
        let (mut ip, mut ia) = (0usize, 0usize);
        for (wi, qp) in blocks.iter().enumerate() {
            let v0 = wi * Self::vars(nc);
            let r0 = wi * Self::rows(np, nc);
            for j in 0..=nc {
                // P: the upper triangle of column j (the slack's column: its diagonal)
                let rows = if j < nc { 0..=j } else { nc..=nc };
                for l in rows {
                    p_nz[ip] = qp.h[l][j];
                    ip += 1;
                    if let Some((_, pr, _, _)) = pattern.as_mut() {
                        pr.push(v0 + l);
                    }
                }
                if let Some((pc, pr, _, _)) = pattern.as_mut() {
                    pc.push(pr.len());
                }
                q[v0 + j] = qp.f[j];
                // A: the rows that can be non-zero in column j
                let torque_rows =
                    [j, nc + j].into_iter().chain((j..np).map(|k| 2 * nc + k)).chain((j..np).map(|k| 2 * nc + np + k));
                let slack_rows = (2 * nc)..(2 * nc + 2 * np + 1);
                let rows: &mut dyn Iterator<Item = usize> =
                    if j < nc { &mut torque_rows.into_iter() } else { &mut slack_rows.into_iter() };
                for row in rows {
                    a_nz[ia] = qp.a[row][j];
                    ia += 1;
                    if let Some((_, _, _, ar)) = pattern.as_mut() {
                        ar.push(r0 + row);
                    }
                }
                if let Some((_, _, ac, ar)) = pattern.as_mut() {
                    ac.push(ar.len());
                }
            }
            b[r0..r0 + qp.m].copy_from_slice(&qp.b[..qp.m]);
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
        let blocks = wheels.map(|d| d.dense(np, nc, w));
        Self::pack(np, nc, &blocks, &mut p_nz, &mut q, &mut a_nz, &mut b, Some((&mut pc, &mut pr, &mut ac, &mut ar)));
        let pm = CscMatrix::new(n, n, pc, pr, p_nz.clone());
        let am = CscMatrix::new(m, n, ac, ar, a_nz.clone());
        let cones = [NonnegativeConeT(m)];
        let solver = DefaultSolver::new(&pm, &q, &am, &b, &cones, settings()).expect("QP dimensions are consistent");
        assert!(solver.is_data_update_allowed(), "clarabel refuses in-place updates");
        Self {
            np,
            nc,
            solver,
            p_nz,
            q,
            a_nz,
            b,
            blocks,
            active: [[false; MAX_ROWS]; WHEELS],
            step_nm: [[0.0; MAX_HORIZON]; WHEELS],
            slack: [0.0; WHEELS],
        }
    }

    /// The wheels' problems of the last [`Qp::solve`] (dense form).
    pub fn problems(&self) -> &[DenseQp; WHEELS] {
        &self.blocks
    }

    /// Build the wheels' problems and solve them: with `structured`, each wheel's block by the
    /// dense solver ([`crate::dense`]), and all four by clarabel if any block fails its check;
    /// otherwise by clarabel (the data updated in place).
    pub fn solve(&mut self, wheels: &[WheelData; WHEELS], w: &Weights, structured: bool) -> QpResult {
        for (block, d) in self.blocks.iter_mut().zip(wheels) {
            *block = d.dense(self.np, self.nc, w);
        }
        if structured {
            let mut iterations = 0;
            let mut all = true;
            for wi in 0..WHEELS {
                // the last solution's active set first (usually the same from sample to sample:
                // one small linear solve; a few working-set changes when it moved), the
                // interior-point method when no optimal set is reached that way
                let block = &self.blocks[wi];
                let Ok(sol) = crate::dense::solve_warm(block, &self.active[wi]) else {
                    all = false;
                    break;
                };
                self.active[wi] = crate::dense::active_set(&sol, block.m);
                for j in 0..self.nc {
                    self.step_nm[wi][j] = sol.x[j] * w.max_torque_nm;
                }
                self.slack[wi] = sol.x[self.nc].max(0.0);
                iterations = iterations.max(sol.iterations);
            }
            if all {
                return QpResult { ok: true, status: SolverStatus::Solved, iterations, checked_fallback: false };
            }
        }
        let mut res = self.solve_clarabel(w);
        res.checked_fallback = structured;
        res
    }

    /// Solve the problems of [`Qp::problems`] with clarabel.
    fn solve_clarabel(&mut self, w: &Weights) -> QpResult {
        Self::pack(self.np, self.nc, &self.blocks, &mut self.p_nz, &mut self.q, &mut self.a_nz, &mut self.b, None);
        let ok_update = self.solver.update_P(&self.p_nz).is_ok()
            && self.solver.update_q(&self.q).is_ok()
            && self.solver.update_A(&self.a_nz).is_ok()
            && self.solver.update_b(&self.b).is_ok();
        if !ok_update {
            return QpResult { ok: false, status: SolverStatus::Unsolved, iterations: 0, checked_fallback: false };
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
        QpResult { ok, status: sol.status, iterations: sol.iterations, checked_fallback: false }
    }

    /// Solve one wheel's problem alone with clarabel (a fresh solver; for checks, not for the
    /// control loop): the solution `x`, row slacks `s` and duals `z`, or `None` if clarabel does
    /// not solve it.
    pub fn clarabel_reference(qp: &DenseQp) -> Option<DenseSolution> {
        let (n, m) = (qp.n, qp.m);
        let (mut pc, mut pr, mut pv) = (vec![0usize], Vec::new(), Vec::new());
        let (mut ac, mut ar, mut av) = (vec![0usize], Vec::new(), Vec::new());
        for j in 0..n {
            for l in 0..=j {
                if qp.h[l][j] != 0.0 {
                    pr.push(l);
                    pv.push(qp.h[l][j]);
                }
            }
            pc.push(pr.len());
            for i in 0..m {
                if qp.a[i][j] != 0.0 {
                    ar.push(i);
                    av.push(qp.a[i][j]);
                }
            }
            ac.push(ar.len());
        }
        let p = CscMatrix::new(n, n, pc, pr, pv);
        let a = CscMatrix::new(m, n, ac, ar, av);
        let cones = [NonnegativeConeT(m)];
        let mut solver = DefaultSolver::new(&p, &qp.f[..n], &a, &qp.b[..m], &cones, settings()).ok()?;
        solver.solve();
        let sol = &solver.solution;
        if !matches!(sol.status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
            return None;
        }
        let mut out =
            DenseSolution { x: [0.0; MAX_VARS], s: [0.0; MAX_ROWS], z: [0.0; MAX_ROWS], iterations: sol.iterations };
        out.x[..n].copy_from_slice(&sol.x);
        out.s[..m].copy_from_slice(&sol.s);
        out.z[..m].copy_from_slice(&sol.z);
        Some(out)
    }
}
