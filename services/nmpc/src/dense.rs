//! A dense primal–dual interior-point solver for one wheel's small QP (the structured solver).
//!
//! The QP of an SQP iteration ([`crate::qp`]) is block-diagonal: each wheel's block has
//! `Nc + 1` variables (the scaled torque steps and the slack) and `2 Nc + 2 Np + 1` inequality
//! rows, 4 and 13 at the paper's horizons. A general sparse conic solver spends most of its time
//! on bookkeeping at that size; this one works on fixed-size arrays on the stack and allocates
//! nothing. It solves
//!
//! ```text
//! min ½ xᵀ H x + fᵀ x    s.t.  A x + s = b,  s ≥ 0
//! ```
//!
//! with Mehrotra's predictor–corrector method (Nocedal & Wright, *Numerical Optimization*,
//! §16.6): with the duals `z ≥ 0`, the residuals `r_d = H x + f + Aᵀ z`, `r_p = A x + s − b` and
//! `r_c = s ∘ z − σ μ e` (plus the predictor's second-order term), each Newton step solves the
//! reduced system
//!
//! ```text
//! (H + Aᵀ W A) Δx = −r_d + Aᵀ S⁻¹ (r_c − Z r_p),   W = Z S⁻¹
//! Δs = −r_p − A Δx,   Δz = −S⁻¹ (r_c + Z Δs)
//! ```
//!
//! by a Cholesky factorisation (`H` is positive definite: the move penalty and the slack weight),
//! once per iteration for both the predictor and the corrector. It starts from `x = 0` (the SQP
//! iterate), `s = z = 1`, and stops when the residuals and the mean complementarity are below
//! [`TOLERANCE`] relative to the data.
//!
//! **The last sample's active set first.** From one sample to the next the active constraints
//! rarely change (usually only the slack's bound, or none), so [`solve_guess`] first solves the
//! equality-constrained problem on the last solution's active rows (a Cholesky factor of `H` and
//! of the small Schur complement). Where that point is not optimal, the working set changes, one
//! row at a time and at most [`MAX_CHANGES`] times: a row whose multiplier is negative leaves it,
//! else the most violated row joins it (a primal–dual active-set iteration, bounded, without a
//! convergence guarantee of its own). A point is kept only if it is optimal for the whole problem
//! (every row satisfied, every multiplier non-negative, the check below); otherwise the
//! interior-point method solves the block from scratch ([`solve_warm`] scales the block once for
//! both). On the 43 392 QPs of two recorded default stops every block is solved this way.
//!
//! **Its own check.** A result is returned only if it is finite and satisfies the optimality
//! conditions to [`CHECK`]: stationarity, primal feasibility of `x` itself (`A x ≤ b`), and
//! complementarity. Otherwise [`solve`] returns `None`, and the caller solves the problem with
//! clarabel, the project's reference solver.

use crate::prediction::MAX_HORIZON;

/// Most variables of one wheel's QP.
pub const MAX_VARS: usize = MAX_HORIZON + 1;
/// Most rows of one wheel's QP.
pub const MAX_ROWS: usize = 4 * MAX_HORIZON + 1;

/// Convergence tolerance (relative to the data's size).
pub const TOLERANCE: f64 = 1e-8;
/// The optimality conditions a returned solution satisfies (relative to the data's size).
pub const CHECK: f64 = 1e-7;
const MAX_ITERATIONS: u32 = 50;

/// One wheel's QP in dense form: `n` variables, `m` rows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DenseQp {
    pub n: usize,
    pub m: usize,
    /// The Hessian (full, symmetric).
    pub h: [[f64; MAX_VARS]; MAX_VARS],
    pub f: [f64; MAX_VARS],
    pub a: [[f64; MAX_VARS]; MAX_ROWS],
    pub b: [f64; MAX_ROWS],
}

impl Default for DenseQp {
    fn default() -> Self {
        Self {
            n: 0,
            m: 0,
            h: [[0.0; MAX_VARS]; MAX_VARS],
            f: [0.0; MAX_VARS],
            a: [[0.0; MAX_VARS]; MAX_ROWS],
            b: [0.0; MAX_ROWS],
        }
    }
}

/// A solution: primal `x`, row slacks `s = b − A x`, duals `z`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DenseSolution {
    pub x: [f64; MAX_VARS],
    pub s: [f64; MAX_ROWS],
    pub z: [f64; MAX_ROWS],
    pub iterations: u32,
}

impl DenseQp {
    fn ax(&self, x: &[f64; MAX_VARS], row: usize) -> f64 {
        (0..self.n).map(|j| self.a[row][j] * x[j]).sum()
    }

    /// The largest violation of the optimality conditions at `(x, z)`, relative to the data
    /// (stationarity, `A x ≤ b`, `z ≥ 0`, complementarity `z_i (b − A x)_i`).
    pub fn kkt_error(&self, x: &[f64; MAX_VARS], z: &[f64; MAX_ROWS]) -> f64 {
        let (n, m) = (self.n, self.m);
        let scale_d = 1.0 + self.f[..n].iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        let scale_p = 1.0 + self.b[..m].iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        let mut err = 0.0_f64;
        for j in 0..n {
            let mut r = self.f[j];
            for l in 0..n {
                r += self.h[j][l] * x[l];
            }
            for i in 0..m {
                r += self.a[i][j] * z[i];
            }
            err = err.max(r.abs() / scale_d);
        }
        for i in 0..m {
            let slack = self.b[i] - self.ax(x, i);
            err = err.max((-slack).max(0.0) / scale_p).max((-z[i]).max(0.0));
            err = err.max((z[i] * slack).abs() / (scale_d * scale_p));
        }
        if err.is_finite() { err } else { f64::INFINITY }
    }
}

/// Jacobi scaling of the variables, `x = D y` with `D_j = 1/√H_jj`: at low speed the torque
/// block's diagonal spans five orders of magnitude (1e13 to 1e8 against the slack's 2e4). The
/// problem in `y`, and `D`.
fn scaled(original: &DenseQp, n: usize, m: usize) -> (DenseQp, [f64; MAX_VARS]) {
    let mut scale = [1.0; MAX_VARS];
    let mut qp = *original;
    for j in 0..n {
        if qp.h[j][j] > 0.0 && qp.h[j][j].is_finite() {
            scale[j] = 1.0 / qp.h[j][j].sqrt();
        }
    }
    for j in 0..n {
        for l in 0..n {
            qp.h[j][l] *= scale[j] * scale[l];
        }
        qp.f[j] *= scale[j];
        for i in 0..m {
            qp.a[i][j] *= scale[j];
        }
    }
    (qp, scale)
}

/// Most working-set changes [`solve_guess`] makes before it gives up.
pub const MAX_CHANGES: u32 = 6;

/// Solve `qp` from the guess that the rows `active` are its active set (the last sample's, say),
/// by a primal-dual active-set iteration: the equality-constrained problem on the working set
/// (the Schur complement of `H`), then the row whose multiplier is most negative leaves the set,
/// or else the most violated row joins it, at most [`MAX_CHANGES`] times. A point is returned
/// only if it is optimal for the whole problem — `A x ≤ b` and every multiplier `≥ 0` to
/// [`CHECK`], and the same optimality check as [`solve`] —, and then it is the problem's exact
/// solution (no interior-point tolerance), with `iterations` 0 (none of the interior point's).
/// `None`: no optimal set was reached (or the rows were dependent), and the caller
/// solves the problem from scratch.
pub fn solve_guess(original: &DenseQp, active: &[bool; MAX_ROWS]) -> Option<DenseSolution> {
    let (n, m) = (original.n, original.m);
    let (qp, scale) = scaled(original, n, m);
    guess_scaled(original, &qp, &scale, active)
}

/// [`solve_guess`] on the problem `qp` scaled from `original` by `scale`.
fn guess_scaled(
    original: &DenseQp,
    qp: &DenseQp,
    scale: &[f64; MAX_VARS],
    active: &[bool; MAX_ROWS],
) -> Option<DenseSolution> {
    let (n, m) = (original.n, original.m);
    // the working set, as row indices; more rows than variables is no usable guess
    let mut rows = [0usize; MAX_VARS];
    let mut k = 0;
    for i in 0..m {
        if active[i] {
            if k == n {
                k = 0;
                break;
            }
            rows[k] = i;
            k += 1;
        }
    }
    // H = L Lᵀ; x = −H⁻¹ (f + A_Wᵀ λ), (A_W H⁻¹ A_Wᵀ) λ = −b_W − A_W H⁻¹ f
    let mut l = qp.h;
    let largest = (0..n).fold(0.0_f64, |a, j| a.max(l[j][j]));
    if !cholesky(&mut l, n, 1e-14 * largest) {
        return None;
    }
    let mut hf = qp.f;
    chol_solve(&l, n, &mut hf); // H⁻¹ f
    let scale_p = 1.0 + original.b[..m].iter().fold(0.0_f64, |a, v| a.max(v.abs()));
    for change in 0..=MAX_CHANGES {
        let mut ha = [[0.0; MAX_VARS]; MAX_VARS]; // H⁻¹ a_r for each working row r
        for (p, &r) in rows[..k].iter().enumerate() {
            let mut col = [0.0; MAX_VARS];
            col[..n].copy_from_slice(&qp.a[r][..n]);
            chol_solve(&l, n, &mut col);
            ha[p] = col;
        }
        let mut schur = [[0.0; MAX_VARS]; MAX_VARS];
        let mut rhs = [0.0; MAX_VARS];
        for (p, &r) in rows[..k].iter().enumerate() {
            for q in 0..k {
                schur[p][q] = (0..n).map(|j| qp.a[r][j] * ha[q][j]).sum();
            }
            rhs[p] = -qp.b[r] - (0..n).map(|j| qp.a[r][j] * hf[j]).sum::<f64>();
        }
        let biggest = (0..k).fold(0.0_f64, |a, p| a.max(schur[p][p]));
        if k > 0 && !cholesky(&mut schur, k, 1e-12 * biggest) {
            return None;
        }
        let mut lambda = rhs;
        if k > 0 {
            chol_solve(&schur, k, &mut lambda);
        }
        // a working row that pulls instead of pushing leaves the set
        let leave = (0..k).filter(|&p| lambda[p] < -CHECK).min_by(|&p, &q| lambda[p].total_cmp(&lambda[q]));
        if let Some(p) = leave {
            rows.copy_within(p + 1..k, p);
            k -= 1;
            continue;
        }
        let mut y = [0.0; MAX_VARS];
        for j in 0..n {
            y[j] = -hf[j] - (0..k).map(|p| lambda[p] * ha[p][j]).sum::<f64>();
        }
        let mut x = [0.0; MAX_VARS];
        for j in 0..n {
            x[j] = y[j] * scale[j];
        }
        // else the most violated row outside the set joins it (`A y = A x` in either scaling)
        let mut s = [0.0; MAX_ROWS];
        let mut join: Option<usize> = None;
        for i in 0..m {
            s[i] = original.b[i] - original.ax(&x, i);
            let outside = !rows[..k].contains(&i);
            if outside && s[i] < -1e-12 * scale_p && join.is_none_or(|j| s[i] < s[j]) {
                join = Some(i);
            }
        }
        if let Some(i) = join {
            if k == n || change == MAX_CHANGES {
                return None;
            }
            rows[k] = i;
            k += 1;
            continue;
        }
        let mut z = [0.0; MAX_ROWS];
        for (p, &r) in rows[..k].iter().enumerate() {
            z[r] = lambda[p].max(0.0);
        }
        if original.kkt_error(&x, &z) > CHECK {
            return None;
        }
        return Some(DenseSolution { x, s, z, iterations: 0 });
    }
    None
}

/// [`solve_guess`], and where it finds no optimal set the interior-point [`solve_checked`] on
/// the same scaled problem (scaled once for both).
pub fn solve_warm(original: &DenseQp, active: &[bool; MAX_ROWS]) -> Result<DenseSolution, Failure> {
    let (n, m) = (original.n, original.m);
    let (qp, scale) = scaled(original, n, m);
    if let Some(sol) = guess_scaled(original, &qp, &scale, active) {
        return Ok(sol);
    }
    interior_point(original, &qp, &scale)
}

/// The rows a solution holds active (its slack below its multiplier): the guess for the next
/// sample's [`solve_guess`].
pub fn active_set(sol: &DenseSolution, m: usize) -> [bool; MAX_ROWS] {
    let mut active = [false; MAX_ROWS];
    for i in 0..m {
        active[i] = sol.z[i] > sol.s[i];
    }
    active
}

/// Cholesky factor (lower) of the `n × n` matrix `m` in place, a pivot that rounding drove
/// below `floor` raised to it (dynamic regularisation, as in clarabel's LDL); `false` if the
/// matrix is not finite.
fn cholesky(m: &mut [[f64; MAX_VARS]; MAX_VARS], n: usize, floor: f64) -> bool {
    for j in 0..n {
        let mut d = m[j][j];
        for k in 0..j {
            d -= m[j][k] * m[j][k];
        }
        if !d.is_finite() {
            return false;
        }
        if d < floor {
            d = floor;
        }
        let d = d.sqrt();
        m[j][j] = d;
        for i in (j + 1)..n {
            let mut v = m[i][j];
            for k in 0..j {
                v -= m[i][k] * m[j][k];
            }
            m[i][j] = v / d;
        }
    }
    true
}

/// Solve `L Lᵀ x = rhs` in place.
fn chol_solve(l: &[[f64; MAX_VARS]; MAX_VARS], n: usize, x: &mut [f64; MAX_VARS]) {
    for i in 0..n {
        let mut v = x[i];
        for k in 0..i {
            v -= l[i][k] * x[k];
        }
        x[i] = v / l[i][i];
    }
    for i in (0..n).rev() {
        let mut v = x[i];
        for k in (i + 1)..n {
            v -= l[k][i] * x[k];
        }
        x[i] = v / l[i][i];
    }
}

/// The largest step in `(0, 1]` that keeps `v + α dv ≥ 0`.
fn max_step(v: &[f64], dv: &[f64]) -> f64 {
    let mut alpha = 1.0_f64;
    for (x, d) in v.iter().zip(dv) {
        if *d < 0.0 {
            alpha = alpha.min(-x / d);
        }
    }
    alpha
}

/// Why [`solve_checked`] returned no solution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Failure {
    /// The reduced matrix was not finite.
    Factorisation,
    /// An iterate was not finite.
    NonFinite,
    /// The iteration limit was reached; the optimality error at the last iterate.
    NotConverged { kkt: f64 },
    /// Converged by its own test, but the result fails the check.
    Check { kkt: f64 },
}

/// Solve `qp`; `None` when the method did not converge or the result fails the check
/// (module docs).
pub fn solve(qp: &DenseQp) -> Option<DenseSolution> {
    solve_checked(qp).ok()
}

/// [`solve`], with the reason of a failure.
pub fn solve_checked(original: &DenseQp) -> Result<DenseSolution, Failure> {
    let (qp, scale) = scaled(original, original.n, original.m);
    interior_point(original, &qp, &scale)
}

/// The interior-point method on `qp`, the problem `original` scaled by `scale`. The paper's
/// horizons (Np = Nc = 3: 4 variables, 13 rows) get a copy with constant sizes (unrolled loops,
/// no bounds checks); every other size the general one.
fn interior_point(original: &DenseQp, qp: &DenseQp, scale: &[f64; MAX_VARS]) -> Result<DenseSolution, Failure> {
    match (original.n, original.m) {
        (4, 13) => solve_sized::<4, 13>(original, qp, scale),
        _ => solve_sized::<MAX_VARS, MAX_ROWS>(original, qp, scale),
    }
}

/// The solver for problems of `N` variables and `M` rows, or of any size up to them when they
/// are the maxima.
fn solve_sized<const N: usize, const M: usize>(
    original: &DenseQp,
    qp: &DenseQp,
    scale: &[f64; MAX_VARS],
) -> Result<DenseSolution, Failure> {
    let (n, m) = if N == MAX_VARS && M == MAX_ROWS { (original.n, original.m) } else { (N, M) };
    debug_assert!(n == original.n && m == original.m && n <= MAX_VARS && m <= MAX_ROWS);
    // the rows' non-zero columns, ascending (the torque bounds have one, the slip rows at most
    // Nc + 1): every product with A runs over them alone
    let mut cols = [[0u8; MAX_VARS]; MAX_ROWS];
    let mut nnz = [0usize; MAX_ROWS];
    for i in 0..m {
        for j in 0..n {
            if qp.a[i][j] != 0.0 {
                cols[i][nnz[i]] = j as u8;
                nnz[i] += 1;
            }
        }
    }
    let row_dot = |i: usize, v: &[f64; MAX_VARS]| {
        let mut r = 0.0;
        for &c in &cols[i][..nnz[i]] {
            r += qp.a[i][c as usize] * v[c as usize];
        }
        r
    };
    // out += Aᵀ y
    let add_at = |y: &[f64; MAX_ROWS], out: &mut [f64; MAX_VARS]| {
        for i in 0..m {
            for &c in &cols[i][..nnz[i]] {
                out[c as usize] += qp.a[i][c as usize] * y[i];
            }
        }
    };
    let scale_d = 1.0 + qp.f[..n].iter().fold(0.0_f64, |a, v| a.max(v.abs()));
    let scale_p = 1.0 + qp.b[..m].iter().fold(0.0_f64, |a, v| a.max(v.abs()));
    let mut x = [0.0; MAX_VARS];
    let mut s = [0.0; MAX_ROWS];
    let mut z = [0.0; MAX_ROWS];
    s[..m].fill(1.0);
    z[..m].fill(1.0);
    let mut converged = false;
    let mut iterations = 0;
    for _ in 0..MAX_ITERATIONS {
        // residuals
        let mut rd = [0.0; MAX_VARS];
        for j in 0..n {
            let mut r = qp.f[j];
            for l in 0..n {
                r += qp.h[j][l] * x[l];
            }
            rd[j] = r;
        }
        add_at(&z, &mut rd);
        let mut rp = [0.0; MAX_ROWS];
        for i in 0..m {
            rp[i] = row_dot(i, &x) + s[i] - qp.b[i];
        }
        let mu = (0..m).map(|i| s[i] * z[i]).sum::<f64>() / m as f64;
        let norm = |v: &[f64]| v.iter().fold(0.0_f64, |a, x| a.max(x.abs()));
        if norm(&rd[..n]) <= TOLERANCE * scale_d && norm(&rp[..m]) <= TOLERANCE * scale_p && mu <= TOLERANCE * 1e-2 {
            converged = true;
            break;
        }
        iterations += 1;
        // the reduced matrix H + Aᵀ W A, factorised once for both solves
        let mut inv_s = [0.0; MAX_ROWS];
        let mut k = qp.h;
        for i in 0..m {
            inv_s[i] = 1.0 / s[i];
            let w = z[i] * inv_s[i];
            let c = &cols[i][..nnz[i]];
            for (p, &cp) in c.iter().enumerate() {
                let aw = qp.a[i][cp as usize] * w;
                for &cq in &c[..=p] {
                    k[cp as usize][cq as usize] += aw * qp.a[i][cq as usize];
                }
            }
        }
        for j in 0..n {
            for l in 0..j {
                k[l][j] = k[j][l];
            }
        }
        let largest = (0..n).fold(0.0_f64, |a, j| a.max(k[j][j]));
        if !cholesky(&mut k, n, 1e-14 * largest) {
            return Err(Failure::Factorisation);
        }
        // one Newton direction for the complementarity target rc
        let direction = |rc: &[f64; MAX_ROWS]| {
            let mut t = [0.0; MAX_ROWS];
            for i in 0..m {
                t[i] = (rc[i] - z[i] * rp[i]) * inv_s[i];
            }
            let mut dx = [0.0; MAX_VARS];
            for j in 0..n {
                dx[j] = -rd[j];
            }
            add_at(&t, &mut dx);
            chol_solve(&k, n, &mut dx);
            let (mut ds, mut dz) = ([0.0; MAX_ROWS], [0.0; MAX_ROWS]);
            for i in 0..m {
                ds[i] = -rp[i] - row_dot(i, &dx);
                dz[i] = -(rc[i] + z[i] * ds[i]) * inv_s[i];
            }
            (dx, ds, dz)
        };
        // predictor (affine scaling)
        let mut rc = [0.0; MAX_ROWS];
        for i in 0..m {
            rc[i] = s[i] * z[i];
        }
        let (_, ds_a, dz_a) = direction(&rc);
        let alpha_a = max_step(&s[..m], &ds_a[..m]).min(max_step(&z[..m], &dz_a[..m]));
        let mu_a = (0..m).map(|i| (s[i] + alpha_a * ds_a[i]) * (z[i] + alpha_a * dz_a[i])).sum::<f64>() / m as f64;
        let sigma = (mu_a / mu).powi(3).min(1.0);
        // corrector
        for i in 0..m {
            rc[i] = s[i] * z[i] + ds_a[i] * dz_a[i] - sigma * mu;
        }
        let (dx, ds, dz) = direction(&rc);
        let alpha = (0.99 * max_step(&s[..m], &ds[..m]).min(max_step(&z[..m], &dz[..m]))).min(1.0);
        for j in 0..n {
            x[j] += alpha * dx[j];
        }
        for i in 0..m {
            s[i] += alpha * ds[i];
            z[i] += alpha * dz[i];
        }
        if !(x[..n].iter().chain(&s[..m]).chain(&z[..m]).all(|v| v.is_finite())) {
            return Err(Failure::NonFinite);
        }
    }
    for j in 0..n {
        x[j] *= scale[j];
    }
    let kkt = original.kkt_error(&x, &z);
    if !converged {
        return Err(Failure::NotConverged { kkt });
    }
    if kkt > CHECK {
        return Err(Failure::Check { kkt });
    }
    for i in 0..m {
        s[i] = original.b[i] - original.ax(&x, i);
    }
    Ok(DenseSolution { x, s, z, iterations })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A box-constrained 2-variable QP with a known solution, one bound active.
    #[test]
    fn solves_a_small_qp_with_an_active_bound() {
        // min (x0 − 2)² + (x1 − 0.5)²,  x0 ≤ 1, x1 ≤ 1, −x ≤ 0
        let mut qp = DenseQp { n: 2, m: 4, ..DenseQp::default() };
        qp.h[0][0] = 2.0;
        qp.h[1][1] = 2.0;
        qp.f[0] = -4.0;
        qp.f[1] = -1.0;
        qp.a[0][0] = 1.0;
        qp.a[1][1] = 1.0;
        qp.a[2][0] = -1.0;
        qp.a[3][1] = -1.0;
        qp.b[..4].copy_from_slice(&[1.0, 1.0, 0.0, 0.0]);
        let sol = solve(&qp).expect("solves");
        assert!((sol.x[0] - 1.0).abs() < 1e-8 && (sol.x[1] - 0.5).abs() < 1e-8, "{:?}", &sol.x[..2]);
        assert!((sol.z[0] - 2.0).abs() < 1e-6, "the bound's multiplier is 2: {}", sol.z[0]);
        assert!(sol.z[1].abs() < 1e-8);
    }

    /// An infeasible problem is not returned as solved.
    #[test]
    fn an_infeasible_problem_fails_the_check() {
        // x ≤ −1 and −x ≤ −1 (x ≥ 1)
        let mut qp = DenseQp { n: 1, m: 2, ..DenseQp::default() };
        qp.h[0][0] = 1.0;
        qp.a[0][0] = 1.0;
        qp.a[1][0] = -1.0;
        qp.b[..2].copy_from_slice(&[-1.0, -1.0]);
        assert!(solve(&qp).is_none());
    }
}
