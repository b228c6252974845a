//! Static solves: the forward equilibrium (pressures to shape) and `f_xg` with the redundancy
//! resolved physically (shared/docs/model.md, section 2.4).
//!
//! * [`solve_equilibrium`]: given chamber pressures `p`, the shape `q` with `A p = N(q)`, by
//!   Newton's method on the total potential `Pi(q) = U_e + U_g - q^T A p` with a backtracking
//!   line search on `Pi` (the pressure work is linear in q because `B` is constant).
//! * [`InverseStatics`]: `f_xg(X)`. Among the configurations with the tip at X, the one whose
//!   holding pressures `f_gp(q)` have the smallest norm while staying inside
//!   `[p_min + margin, p_max - margin]`. The tip is an equality constraint; the pressure norm and
//!   a stiff quadratic penalty on leaving the margin band form a least-squares objective. Each
//!   iteration solves the Gauss-Newton KKT system of that constrained least-squares problem with
//!   Levenberg damping in the metric `W` and accepts steps on an exact-penalty merit function.
//!   An unreachable target (no equilibrium inside the hard limits has the tip there) falls back
//!   to the nearest reachable equilibrium (tip error minimised with the hard limits as a stiff
//!   penalty) and is flagged; the result is never NaN.

use nalgebra::{DMatrix, DVector, Vector3};

use super::arm::{ArmModel, Statics};
use crate::config::FeedforwardParams;

/// Outcome of a forward equilibrium solve.
#[derive(Debug, Clone)]
pub struct Equilibrium {
    /// The equilibrium configuration.
    pub q: DVector<f64>,
    /// Newton iterations used.
    pub iterations: usize,
    /// Largest entry of `N(q) - A p` at the end, N or N m.
    pub residual: f64,
    /// True if the residual reached the tolerance.
    pub converged: bool,
}

/// Solves `A p = N(q)` for `q` from `q0` (shared/docs/model.md, section 2.4; the test of f_gp).
pub fn solve_equilibrium(
    st: &mut Statics,
    pressures: &[f64],
    q0: &DVector<f64>,
    tolerance: f64,
    max_iterations: usize,
) -> Equilibrium {
    let n = st.model.coords();
    let mut ap = DVector::zeros(n);
    st.model.add_pressure_force(pressures, &mut ap);
    let mut q = q0.clone();
    let potential = |st: &mut Statics, q: &DVector<f64>| {
        st.update(q);
        st.potential_energy(q) - q.dot(&ap)
    };
    let mut pi = potential(st, &q);
    let mut residual = f64::INFINITY;
    for it in 0..max_iterations {
        let g = st.static_load() - &ap;
        residual = g.amax();
        if residual < tolerance {
            return Equilibrium {
                q,
                iterations: it,
                residual,
                converged: true,
            };
        }
        let mut k = st.stiffness(&q);
        // Newton direction; if the stiffness is not positive definite, damp it until it is.
        let mut damping = 0.0;
        let dir = loop {
            let mut kd = k.clone();
            for d in 0..n {
                kd[(d, d)] += damping;
            }
            if let Some(ch) = kd.cholesky() {
                break -ch.solve(&g);
            }
            damping = if damping == 0.0 {
                1e-3 * k.diagonal().amax()
            } else {
                damping * 10.0
            };
            if !damping.is_finite() {
                k.fill_with_identity();
                damping = 1.0;
            }
        };
        // Backtracking on the potential (Armijo).
        let slope = g.dot(&dir);
        let mut step = 1.0;
        let mut accepted = false;
        for _ in 0..40 {
            let trial = &q + &dir * step;
            let pt = potential(st, &trial);
            // Near convergence the potential's change drowns in rounding: then accept a step that
            // reduces the residual instead.
            let better_residual = (st.static_load() - &ap).amax() < (1.0 - 1e-4 * step) * residual;
            if pt.is_finite() && (pt <= pi + 1e-4 * step * slope || better_residual) {
                q = trial;
                pi = pt;
                accepted = true;
                break;
            }
            step *= 0.5;
        }
        if !accepted {
            st.update(&q);
            let g = st.static_load() - &ap;
            return Equilibrium {
                q,
                iterations: it + 1,
                residual: g.amax(),
                converged: g.amax() < tolerance,
            };
        }
    }
    st.update(&q);
    residual = residual.min((st.static_load() - &ap).amax());
    Equilibrium {
        converged: residual < tolerance,
        q,
        iterations: max_iterations,
        residual,
    }
}

/// How far a holding pressure lies outside the margin band `[lo, hi]` (signed; 0 inside).
fn band_violation(p: f64, lo: f64, hi: f64) -> f64 {
    if p > hi {
        p - hi
    } else if p < lo {
        p - lo
    } else {
        0.0
    }
}

/// Result of `f_xg`.
#[derive(Debug, Clone)]
pub struct InverseSolution {
    /// The configuration q = f_xg(X).
    pub q: DVector<f64>,
    /// Its holding pressures f_gp(q), Pa.
    pub pressures_pa: DVector<f64>,
    /// Tip position f_gx(q), m.
    pub tip_m: Vector3<f64>,
    /// |f_gx(q) - X|, m.
    pub residual_m: f64,
    /// True if a chamber sits on (or beyond) the margin band.
    pub bound_active: bool,
    /// False if X is not a reachable equilibrium inside the hard pressure limits: `q` is then the
    /// nearest reachable one.
    pub reachable: bool,
    /// Iterations used.
    pub iterations: usize,
}

/// `f_xg` with the redundancy resolved physically (shared/docs/model.md, section 2.4),
/// warm-startable.
#[derive(Debug, Clone)]
pub struct InverseStatics {
    st: Statics,
    params: FeedforwardParams,
    metric: DVector<f64>,
    /// Weight of the margin-band penalty relative to the pressure norm.
    band_weight: f64,
    /// The last solve: its target, its start and its solution. The solve is deterministic, so
    /// the same target from the same start (bit for bit: a hold that has reached its fixed
    /// point) returns it without solving again.
    last: Option<(Vector3<f64>, DVector<f64>, InverseSolution)>,
    /// Steps on the Hessian of the Lagrangian (the tip constraint's curvature included); false:
    /// Gauss-Newton steps on the objective's Hessian alone (the reference of the tests).
    curvature: bool,
}

/// True if `a` and `b` are the same numbers bit for bit.
fn same_bits<'a>(
    a: impl IntoIterator<Item = &'a f64>,
    b: impl IntoIterator<Item = &'a f64>,
) -> bool {
    let (mut a, mut b) = (a.into_iter(), b.into_iter());
    loop {
        match (a.next(), b.next()) {
            (None, None) => return true,
            (Some(x), Some(y)) if x.to_bits() == y.to_bits() => {}
            _ => return false,
        }
    }
}

impl InverseStatics {
    /// A solver on `model` (one segment per section).
    pub fn new(model: ArmModel, params: FeedforwardParams) -> Self {
        assert_eq!(
            model.segments_per_section, 1,
            "f_xg works on the controller's model"
        );
        let metric = Self::metric_of(&model);
        Self {
            st: Statics::new(model),
            params,
            metric,
            band_weight: 1e6,
            last: None,
            curvature: true,
        }
    }

    /// The solver with Gauss-Newton steps (no constraint curvature): the slower reference.
    #[cfg(test)]
    fn gauss_newton(mut self) -> Self {
        self.curvature = false;
        self
    }

    /// The metric W (diagonal) of configuration steps: `1/l0^2` on lengths, 1 on the bending
    /// coordinates (rad), so that metres and radians are not mixed.
    pub fn metric(&self) -> &DVector<f64> {
        &self.metric
    }

    fn metric_of(model: &ArmModel) -> DVector<f64> {
        DVector::from_fn(model.coords(), |i, _| {
            if i % 3 == 0 {
                1.0 / model.natural_length_m[i / 3].powi(2)
            } else {
                1.0
            }
        })
    }

    /// The model solved on.
    pub fn model(&self) -> &ArmModel {
        &self.st.model
    }

    /// Mutable access to the statics evaluator (shared with callers that need N(q) or J).
    pub fn statics(&mut self) -> &mut Statics {
        self.last = None;
        &mut self.st
    }

    fn band(&self) -> (f64, f64) {
        let m = &self.st.model;
        (
            m.p_min_pa + self.params.pressure_margin_pa,
            m.p_max_pa - self.params.pressure_margin_pa,
        )
    }

    /// Least-squares residual of the pressure objective at the current update: rows `p/ps` and
    /// `sqrt(w) (p - band)/ps` for chambers outside `[lo, hi]` (zero rows inside), with the
    /// holding pressures `p`.
    fn residual(&self, lo: f64, hi: f64, w: f64) -> (DVector<f64>, DVector<f64>) {
        let m = self.st.model.chambers();
        let ps = self.st.model.p_max_pa - self.st.model.p_min_pa;
        let p = self.st.model.holding_pressures(self.st.static_load());
        let sw = w.sqrt();
        let mut r = DVector::zeros(2 * m);
        for j in 0..m {
            r[j] = p[j] / ps;
            let v = band_violation(p[j], lo, hi);
            if v != 0.0 {
                r[m + j] = sw * v / ps;
            }
        }
        (r, p)
    }

    /// The Jacobian of [`InverseStatics::residual`] at `q` with holding pressures `p`:
    /// `dp/dq = blockdiag((A_d B^T)^-1) dN/dq` scaled as the residual's rows (the band rows only
    /// where the band is violated). Costs a stiffness evaluation: computed only for accepted
    /// iterates that the solver steps from. With the tip constraint's multiplier `y`, also the
    /// constraint's curvature `d(J^T y)/dq` (from the same perturbed kinematics).
    fn residual_jacobian(
        &mut self,
        q: &DVector<f64>,
        p: &DVector<f64>,
        lo: f64,
        hi: f64,
        w: f64,
        y: Option<&Vector3<f64>>,
    ) -> (DMatrix<f64>, Option<DMatrix<f64>>) {
        let m = self.st.model.chambers();
        let ps = self.st.model.p_max_pa - self.st.model.p_min_pa;
        let (k, curvature) = self.st.stiffness_and_curvature(q, y);
        // dp/dq, column by column: f_gp is linear in the load, segment by segment.
        let mut dp = DMatrix::zeros(m, q.len());
        for c in 0..q.len() {
            for i in 0..self.st.model.segments {
                let load = Vector3::new(k[(3 * i, c)], k[(3 * i + 1, c)], k[(3 * i + 2, c)]);
                let pc = self.st.model.actuation.pressures_for(&load);
                for a in 0..3 {
                    dp[(3 * i + a, c)] = pc[a];
                }
            }
        }
        let sw = w.sqrt();
        let mut jr = DMatrix::zeros(2 * m, q.len());
        for j in 0..m {
            for c in 0..q.len() {
                jr[(j, c)] = dp[(j, c)] / ps;
            }
            if band_violation(p[j], lo, hi) != 0.0 {
                let f = sw / ps;
                for c in 0..q.len() {
                    jr[(m + j, c)] = dp[(j, c)] * f;
                }
            }
        }
        (jr, curvature)
    }

    /// `f_xg(target)`, warm-started at `q0`. Leaves the statics updated at the solution.
    pub fn solve(&mut self, target: &Vector3<f64>, q0: &DVector<f64>) -> InverseSolution {
        if let Some((x, start, sol)) = &self.last
            && same_bits(x.iter(), target.iter())
            && same_bits(start.iter(), q0.iter())
        {
            let sol = sol.clone();
            self.st.update(&sol.q);
            return sol;
        }
        let sol = self.solve_from(target, q0);
        self.last = Some((*target, q0.clone(), sol.clone()));
        sol
    }

    /// [`InverseStatics::solve`] without the memo of the last solve.
    fn solve_from(&mut self, target: &Vector3<f64>, q0: &DVector<f64>) -> InverseSolution {
        let (lo, hi) = self.band();
        let bad_start = q0.iter().any(|v| !v.is_finite()) || q0.len() != self.st.model.coords();
        let q_start = if bad_start {
            self.st.model.straight(target.norm().max(0.1))
        } else {
            q0.clone()
        };
        if target.iter().any(|v| !v.is_finite()) {
            return self.finish(q_start, target, 0, false);
        }
        let (q, iterations, ok) = self.constrained(target, &q_start, lo, hi);
        let sol = self.finish(q.clone(), target, iterations, ok);
        if sol.reachable {
            return sol;
        }
        // Nearest reachable equilibrium: minimise the tip error with the hard limits as a stiff
        // penalty band.
        let qf = self.nearest(target, &q);
        let mut out = self.finish(qf, target, iterations + self.params.max_iterations, false);
        out.reachable = false;
        out
    }

    fn finish(
        &mut self,
        q: DVector<f64>,
        target: &Vector3<f64>,
        iterations: usize,
        ok: bool,
    ) -> InverseSolution {
        self.st.update(&q);
        let tip = self.st.tip();
        let load = self.st.static_load().clone();
        let p = self.st.model.holding_pressures(&load);
        let (lo, hi) = self.band();
        let tol = 1.0; // Pa
        let bound_active = p.iter().any(|&v| v <= lo + 1e3 || v >= hi - 1e3);
        let within_hard = p
            .iter()
            .all(|&v| v >= self.st.model.p_min_pa - tol && v <= self.st.model.p_max_pa + tol);
        let residual = if target.iter().all(|v| v.is_finite()) {
            (tip - target).norm()
        } else {
            f64::INFINITY
        };
        InverseSolution {
            reachable: ok && within_hard && residual <= 1e-9 && p.iter().all(|v| v.is_finite()),
            q,
            pressures_pa: p,
            tip_m: tip,
            residual_m: residual,
            bound_active,
            iterations,
        }
    }

    /// Moves `q` onto the manifold `f_gx(q) = target` by Newton steps of minimum norm in the
    /// metric W (the warm-started f_xg of the estimator: from the feedforward configuration to
    /// the nearest configuration with the tip at `target`). Returns false if it did not reach
    /// the tolerance; `q` is then the closest point found. Leaves the statics updated at `q`.
    pub fn project(&mut self, target: &Vector3<f64>, q: &mut DVector<f64>) -> bool {
        if target.iter().any(|v| !v.is_finite()) {
            return false;
        }
        self.restore(target, q)
    }

    /// The minimum-norm velocity `q'` in the metric W with `J(q) q' = tip_velocity`
    /// (shared/docs/model.md, section 2.9), at the configuration of the last update.
    pub fn min_norm_velocity(&self, tip_velocity: &Vector3<f64>) -> Option<DVector<f64>> {
        let j = self.st.tip_jacobian();
        let n = j.ncols();
        let jw = DMatrix::from_fn(3, n, |r, k| j[(r, k)] / self.metric[k]);
        let y = (&jw * j.transpose()).cholesky()?.solve(tip_velocity);
        Some(jw.transpose() * y)
    }

    fn restore(&mut self, target: &Vector3<f64>, q: &mut DVector<f64>) -> bool {
        let n = q.len();
        self.st.update(q);
        let mut err = (target - self.st.tip()).norm();
        for _ in 0..30 {
            if err < self.params.tolerance_m {
                return true;
            }
            let j = self.st.tip_jacobian().into_owned();
            let c = target - self.st.tip();
            let winv = self.metric.map(|m| 1.0 / m);
            let jw = DMatrix::from_fn(3, n, |r, k| j[(r, k)] * winv[k]);
            let Some(y) = (&jw * j.transpose()).cholesky().map(|ch| ch.solve(&c)) else {
                return false;
            };
            let dq = jw.transpose() * y;
            let mut step = 1.0;
            let mut moved = false;
            for _ in 0..20 {
                let trial = &*q + &dq * step;
                if trial.iter().all(|v| v.is_finite()) && (0..n / 3).all(|i| trial[3 * i] > 0.0) {
                    self.st.update(&trial);
                    let e = (target - self.st.tip()).norm();
                    if e < err {
                        *q = trial;
                        err = e;
                        moved = true;
                        break;
                    }
                }
                step *= 0.5;
            }
            if !moved {
                self.st.update(q);
                return err < self.params.tolerance_m;
            }
        }
        err < self.params.tolerance_m
    }

    /// Feasible-path Gauss-Newton: a KKT step of the linearised problem, then restoration onto
    /// the tip manifold; accepted when the objective decreases (Levenberg damping otherwise).
    fn constrained(
        &mut self,
        target: &Vector3<f64>,
        q0: &DVector<f64>,
        lo: f64,
        hi: f64,
    ) -> (DVector<f64>, usize, bool) {
        let n = q0.len();
        let mut q = q0.clone();
        if !self.restore(target, &mut q) {
            return (q, 0, false);
        }
        let w = self.band_weight;
        let mut mu = 1e-8;
        let (mut r, p) = self.residual(lo, hi, w);
        // The Jacobian of the residual at `q`, computed when a step is taken from `q` (an
        // iterate that ends the solve never needs it).
        let mut jr_at = Some(p);
        let mut jr = DMatrix::zeros(0, 0);
        // The tip constraint's multiplier of the last accepted step, and the Hessian of the
        // Lagrangian at the current iterate.
        let mut y: Option<Vector3<f64>> = None;
        let mut h = DMatrix::zeros(0, 0);
        for it in 0..self.params.max_iterations {
            if let Some(p) = jr_at.take() {
                let y = y.as_ref().filter(|_| self.curvature);
                let (j, curvature) = self.residual_jacobian(&q, &p, lo, hi, w, y);
                jr = j;
                // Sequential quadratic programming: the Gauss-Newton Hessian of the objective
                // plus the tip constraint's curvature weighted by its multiplier (without it
                // the steps converge only linearly along the curved tip manifold).
                h = jr.transpose() * &jr;
                if let Some(cm) = curvature {
                    h += cm;
                }
            }
            self.st.update(&q);
            let jt = self.st.tip_jacobian().into_owned();
            let c = target - self.st.tip();
            let g = jr.transpose() * &r;
            let f0 = r.norm_squared();
            let mut accepted = None;
            for _ in 0..25 {
                let mut kkt = DMatrix::zeros(n + 3, n + 3);
                kkt.view_mut((0, 0), (n, n)).copy_from(&h);
                for d in 0..n {
                    kkt[(d, d)] += mu * self.metric[d];
                }
                kkt.view_mut((n, 0), (3, n)).copy_from(&jt);
                kkt.view_mut((0, n), (n, 3)).copy_from(&jt.transpose());
                let mut rhs = DVector::zeros(n + 3);
                rhs.rows_mut(0, n).copy_from(&(-&g));
                rhs.rows_mut(n, 3).copy_from(&c);
                let Some(sol) = kkt.lu().solve(&rhs) else {
                    mu *= 10.0;
                    continue;
                };
                // Converged when the quadratic model predicts no decrease that the test below
                // would take as progress: trying the step (and the damped ones after it,
                // rejected on rounding noise) would not change the answer beyond that.
                let dq = sol.rows(0, n);
                let predicted = -2.0 * (g.dot(&dq) + 0.5 * dq.dot(&(&h * dq)));
                if predicted.abs() <= 1e-10 * f0 {
                    return (q, it + 1, true);
                }
                let mut trial = &q + dq;
                if !self.restore(target, &mut trial) {
                    mu *= 10.0;
                    continue;
                }
                // The residual only: a rejected trial needs no Jacobian.
                let (rt, pt) = self.residual(lo, hi, w);
                let ft = rt.norm_squared();
                if ft <= f0 {
                    let dq = &trial - &q;
                    let step_w = dq
                        .iter()
                        .zip(self.metric.iter())
                        .map(|(d, m)| d * d * m)
                        .sum::<f64>()
                        .sqrt();
                    let multiplier = Vector3::new(sol[n], sol[n + 1], sol[n + 2]);
                    accepted = Some((trial, rt, pt, step_w, f0 - ft, multiplier));
                    break;
                }
                mu *= 10.0;
            }
            let Some((trial, rt, pt, step_w, decrease, multiplier)) = accepted else {
                // No descent left at any damping: a stationary point of the objective.
                return (q, it + 1, true);
            };
            q = trial;
            r = rt;
            jr_at = Some(pt);
            y = multiplier
                .iter()
                .all(|v| v.is_finite())
                .then_some(multiplier);
            mu = (mu / 10.0).max(1e-12);
            if step_w < 1e-8 || decrease <= 1e-10 * f0 {
                return (q, it + 1, true);
            }
        }
        (q, self.params.max_iterations, true)
    }

    fn nearest(&mut self, target: &Vector3<f64>, q0: &DVector<f64>) -> DVector<f64> {
        self.st.update(q0);
        let p0 = self.st.model.holding_pressures(self.st.static_load());
        nearest_equilibrium(
            &mut self.st,
            target,
            p0.as_slice(),
            q0,
            self.params.max_iterations.min(60),
        )
        .q
    }
}

/// Outcome of [`nearest_equilibrium`].
#[derive(Debug, Clone)]
pub struct NearestEquilibrium {
    /// Chamber pressures, inside the hard limits, Pa.
    pub pressures_pa: DVector<f64>,
    /// Their equilibrium configuration.
    pub q: DVector<f64>,
    /// Distance from the equilibrium's tip to the target, m.
    pub tip_error_m: f64,
}

/// The nearest reachable equilibrium of any model (the plant's too): chamber pressures inside
/// the hard limits whose equilibrium puts the tip as close as possible to `target`, by
/// projected Gauss-Newton in pressure space with the tip sensitivity `J K^-1 A` (implicit
/// function theorem), started at pressures `p0` (clamped) and shape `q0`.
pub fn nearest_equilibrium(
    st: &mut Statics,
    target: &Vector3<f64>,
    p0: &[f64],
    q0: &DVector<f64>,
    max_iterations: usize,
) -> NearestEquilibrium {
    let (p_min, p_max) = (st.model.p_min_pa, st.model.p_max_pa);
    let model = st.model.clone();
    let a = model.pressure_matrix();
    let mut p = DVector::from_fn(model.chambers(), |j, _| {
        let v = p0.get(j).copied().unwrap_or(p_min);
        if v.is_finite() {
            v.clamp(p_min, p_max)
        } else {
            p_min
        }
    });
    let eq_tol = 1e-9;
    let mut q = solve_equilibrium(st, p.as_slice(), q0, eq_tol, 100).q;
    if q.iter().any(|v| !v.is_finite()) {
        q = model.straight(model.natural_length_m.iter().sum());
    }
    let target = if target.iter().all(|v| v.is_finite()) {
        *target
    } else {
        st.update(&q);
        st.tip()
    };
    let mut mu = 1e-12;
    for _ in 0..max_iterations {
        st.update(&q);
        let e = st.tip() - target;
        let err0 = e.norm();
        let k = st.stiffness(&q);
        let Some(kinv_a) = k.clone().lu().solve(&a) else {
            break;
        };
        let s = st.tip_jacobian() * kinv_a; // 3 x chambers
        // Free chambers: not at a bound that the descent direction pushes through.
        let grad = s.transpose() * e;
        let free: Vec<usize> = (0..p.len())
            .filter(|&j| !((p[j] <= p_min && grad[j] > 0.0) || (p[j] >= p_max && grad[j] < 0.0)))
            .collect();
        if free.is_empty() {
            break;
        }
        let sf = DMatrix::from_fn(3, free.len(), |r, c| s[(r, free[c])]);
        let mut improved = false;
        for _ in 0..20 {
            let mut h = sf.transpose() * &sf;
            for d in 0..free.len() {
                h[(d, d)] += mu + 1e-18;
            }
            let Some(ch) = h.cholesky() else {
                mu = mu.max(1e-15) * 10.0;
                continue;
            };
            let dp = -ch.solve(&(sf.transpose() * e));
            let mut pt = p.clone();
            for (c, &j) in free.iter().enumerate() {
                pt[j] = (p[j] + dp[c]).clamp(p_min, p_max);
            }
            let eq = solve_equilibrium(st, pt.as_slice(), &q, eq_tol, 100);
            if eq.q.iter().all(|v| v.is_finite()) {
                st.update(&eq.q);
                let et = (st.tip() - target).norm();
                if et < err0 {
                    improved = err0 - et > 1e-13;
                    p = pt;
                    q = eq.q;
                    mu = (mu / 10.0).max(1e-15);
                    break;
                }
            }
            mu = mu.max(1e-15) * 10.0;
        }
        if !improved {
            break;
        }
    }
    st.update(&q);
    NearestEquilibrium {
        tip_error_m: (st.tip() - target).norm(),
        pressures_pa: p,
        q,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Params;
    use crate::model::kinematics::tip_position;

    fn solver() -> (Params, InverseStatics) {
        let p = Params::default_arm();
        let s = InverseStatics::new(ArmModel::controller(&p.arm), p.feedforward.clone());
        (p, s)
    }

    /// Every waypoint of the paper's runs (the scenarios in `launch/scenarios/`), as (x, y, z).
    pub(crate) fn paper_waypoints() -> Vec<Vector3<f64>> {
        let mut pts = vec![
            Vector3::new(0.0, 0.0, 0.56),
            Vector3::new(0.16, 0.0, 0.53),
            Vector3::new(0.1, 0.0, 0.57),
            Vector3::new(0.2, 0.0, 0.53),
            Vector3::new(-0.2, 0.0, 0.53),
        ];
        for k in 0..8 {
            let a = k as f64 * std::f64::consts::FRAC_PI_4;
            pts.push(Vector3::new(0.12 * a.cos(), 0.12 * a.sin(), 0.53));
        }
        pts
    }

    /// f_xg then f_gx returns the target within 1e-9 m, with the holding pressures inside the
    /// hard limits and at least half the margin from them, for every waypoint of the paper's
    /// runs. (Where the full margin band is infeasible at a target, as on part of the circle,
    /// the solver minimises the violation of the band: the margin is a soft objective, the
    /// limits are hard.)
    #[test]
    fn inverse_statics_round_trips_paper_waypoints() {
        let (p, mut s) = solver();
        let lo = p.arm.p_min_pa + 0.5 * p.feedforward.pressure_margin_pa;
        let hi = p.arm.p_max_pa - 0.5 * p.feedforward.pressure_margin_pa;
        let q0 = s.model().straight(0.56);
        for x in paper_waypoints() {
            let sol = s.solve(&x, &q0);
            assert!(sol.reachable, "{x:?} unreachable: {sol:?}");
            let back = tip_position(&sol.q);
            assert!((back - x).norm() < 1e-9, "{x:?}: tip {back:?}");
            for &pr in sol.pressures_pa.iter() {
                assert!(pr >= lo && pr <= hi, "{x:?}: pressure {pr} outside band");
            }
        }
    }

    /// The memo of the last solve changes the cost, not the answer: along a hold (the same
    /// target from the previous solution, as the feedforward solves it every tick) and a move,
    /// every solve equals, bit for bit, the solve of a fresh solver (no memo) from the same
    /// start, and leaves the statics at the solution.
    #[test]
    fn memoised_solve_equals_a_fresh_solve_bit_for_bit() {
        let (p, mut s) = solver();
        let model = s.model().clone();
        let mut q = model.straight(0.56);
        let targets = (0..40).map(|k| {
            let a = (k.max(20) - 20) as f64 / 20.0;
            Vector3::new(0.1 * a, 0.0, 0.56 - 0.02 * a)
        });
        let mut hits = 0;
        for x in targets {
            let mut fresh = InverseStatics::new(model.clone(), p.feedforward.clone());
            let want = fresh.solve_from(&x, &q);
            let got = s.solve(&x, &q);
            hits += usize::from(same_bits(q.iter(), got.q.iter()));
            assert!(same_bits(got.q.iter(), want.q.iter()), "{x:?}");
            assert!(same_bits(got.pressures_pa.iter(), want.pressures_pa.iter()));
            assert_eq!(got.residual_m.to_bits(), want.residual_m.to_bits());
            assert_eq!(
                (got.reachable, got.bound_active, got.iterations),
                (want.reachable, want.bound_active, want.iterations)
            );
            assert_eq!(s.st.tip(), fresh.st.tip());
            q = got.q;
        }
        // The hold reaches its fixed point: the memo is used there.
        assert!(hits >= 10, "{hits} solves at a fixed point");
    }

    /// The steps on the Lagrangian's Hessian reach the optimum that the Gauss-Newton steps
    /// (the objective's Hessian alone) reach, in fewer iterations: along the reach move, each
    /// warm-started at its own previous solution, the tips are on the targets and the holding
    /// pressures agree to 0.1 % of their range (the redundancy's optimum to the solvers'
    /// tolerance, as the feedforward's warm-start test).
    #[test]
    fn lagrangian_steps_reach_the_gauss_newton_optimum_in_fewer_iterations() {
        let (p, mut fast) = solver();
        let mut slow = fast.clone().gauss_newton();
        let (start, goal) = (Vector3::new(0.0, 0.0, 0.56), Vector3::new(0.16, 0.0, 0.53));
        let mut q_fast = fast.model().straight(0.56);
        let mut q_slow = q_fast.clone();
        let (mut it_fast, mut it_slow, mut max_dp) = (0, 0, 0.0f64);
        for k in 0..=100 {
            let a = k as f64 / 100.0;
            let x = start + (goal - start) * (a * a * (3.0 - 2.0 * a));
            let f = fast.solve(&x, &q_fast);
            let s = slow.solve(&x, &q_slow);
            assert!(f.reachable && s.reachable, "k {k}");
            assert!(f.residual_m <= 1e-9 && s.residual_m <= 1e-9, "k {k}");
            max_dp = max_dp.max((&f.pressures_pa - &s.pressures_pa).amax());
            it_fast += f.iterations;
            it_slow += s.iterations;
            q_fast = f.q;
            q_slow = s.q;
        }
        eprintln!("largest pressure difference {max_dp:.2} Pa; iterations {it_fast} vs {it_slow}");
        let range = p.arm.p_max_pa - p.arm.p_min_pa;
        assert!(
            max_dp < 1e-3 * range,
            "pressures differ by up to {max_dp} Pa"
        );
        // Here about half the iterations (these steps are 1.6 mm apart; along the track's 1 ms
        // setpoints the closed-loop run takes a fifth of them).
        assert!(
            3 * it_fast < 2 * it_slow,
            "iterations {it_fast} vs {it_slow}"
        );
    }

    /// A forward static solve (pressures -> shape) followed by f_gp returns the same pressures.
    #[test]
    fn forward_static_solve_then_f_gp_returns_pressures() {
        let (_, mut s) = solver();
        let pressures = [2.0e5, 3.5e5, 1.2e5, 1.5e5, 2.5e5, 4.0e5];
        let model = s.model().clone();
        let st = s.statics();
        let eq = solve_equilibrium(st, &pressures, &model.straight(0.5), 1e-9, 100);
        assert!(eq.converged, "{eq:?}");
        st.update(&eq.q);
        let back = model.holding_pressures(st.static_load());
        for (a, b) in back.iter().zip(pressures.iter()) {
            assert!((a - b).abs() < 1e-3, "{back:?} vs {pressures:?}");
        }
    }

    /// An unreachable target gives the nearest reachable equilibrium, flagged, never NaN.
    #[test]
    fn unreachable_target_is_flagged_and_finite() {
        let (p, mut s) = solver();
        let q0 = s.model().straight(0.56);
        for x in [
            Vector3::new(0.0, 0.0, 2.0),
            Vector3::new(1.5, 0.0, 0.3),
            Vector3::new(0.0, 1.0, -1.0),
            Vector3::new(f64::NAN, 0.0, 0.5),
        ] {
            let sol = s.solve(&x, &q0);
            assert!(!sol.reachable, "{x:?} should be unreachable");
            assert!(sol.q.iter().all(|v| v.is_finite()), "{x:?}: {sol:?}");
            assert!(sol.pressures_pa.iter().all(|v| v.is_finite()));
            for &pr in sol.pressures_pa.iter() {
                assert!(
                    pr >= p.arm.p_min_pa - 1e3 && pr <= p.arm.p_max_pa + 1e3,
                    "{x:?}: {pr}"
                );
            }
        }
        // The far target along the axis: the nearest equilibrium is straight and as long as the
        // limits allow, so the tip points at the target.
        let sol = s.solve(&Vector3::new(0.0, 0.0, 2.0), &q0);
        assert!(sol.tip_m.x.abs() < 1e-3 && sol.tip_m.z > 0.6, "{sol:?}");
    }

    /// Every waypoint of the paper's runs is also reachable by the plant (n = 4, 16 masses):
    /// some pressures inside the limits hold its tip there.
    #[test]
    fn paper_waypoints_are_reachable_by_the_plant() {
        let (p, mut s) = solver();
        let plant = ArmModel::plant(&p.arm, &p.plant);
        let mut st = Statics::new(plant.clone());
        let q0 = s.model().straight(0.56);
        for x in paper_waypoints() {
            let ff = s.solve(&x, &q0);
            let start = plant.straight(0.56);
            let near = nearest_equilibrium(&mut st, &x, ff.pressures_pa.as_slice(), &start, 60);
            assert!(
                near.tip_error_m < 1e-7,
                "{x:?}: plant misses by {} m",
                near.tip_error_m
            );
            for &pr in near.pressures_pa.iter() {
                assert!(pr >= p.arm.p_min_pa && pr <= p.arm.p_max_pa);
            }
        }
    }
}
