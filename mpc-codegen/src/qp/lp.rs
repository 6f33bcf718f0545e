//! The generator's small offline LPs and QPs, solved by the dense interior-point
//! method of [`super::ipm`] (no sparse solver in what `mpc!` compiles), and, with the
//! `reference` feature, the dense-to-CSC conversion the Clarabel reference engine needs.

use nalgebra::{DMatrix, DVector};

/// Feasibility and gap tolerance of the redundancy LPs.
pub(crate) const LP_TOL: f64 = 1e-10;

/// Iteration budget of the offline problems (the method needs 10–40).
const MAX_ITER: usize = 200;

/// Converts a dense matrix to CSC, keeping exact non-zeros; with `upper_only` only the
/// entries on or above the diagonal (Clarabel's P).
#[cfg(feature = "reference")]
pub(crate) fn dense_to_csc(
    a: &DMatrix<f64>,
    upper_only: bool,
) -> clarabel::algebra::CscMatrix<f64> {
    let (nr, nc) = a.shape();
    let mut colptr = Vec::with_capacity(nc + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for j in 0..nc {
        let last = if upper_only { (j + 1).min(nr) } else { nr };
        for i in 0..last {
            let v = a[(i, j)];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    clarabel::algebra::CscMatrix::new(nr, nc, colptr, rowval, nzval)
}

/// Maximises `c'e` subject to `A e <= b`; returns the attained value. The caller makes
/// sure the LP is bounded and feasible; anything else is an error.
pub(crate) fn lp_max(c: &DVector<f64>, a: &DMatrix<f64>, b: &DVector<f64>) -> Result<f64, String> {
    lp_argmax(c, a, b).map(|(v, _)| v)
}

/// [`lp_max`] with the maximiser.
pub(crate) fn lp_argmax(
    c: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
) -> Result<(f64, DVector<f64>), String> {
    let x = qp_ineq(None, &(-c), a, b, LP_TOL)?;
    Ok((c.dot(&x), x))
}

/// `argmin ½ x'Px + q'x  s.t.  A x <= b` (`p` symmetric positive semidefinite, `None`
/// for an LP), with gap and feasibility tolerance `tol`. Anything but a converged answer
/// (infeasible, unbounded, not converged) is an error naming it: callers then take the
/// conservative branch.
pub(crate) fn qp_ineq(
    p: Option<&DMatrix<f64>>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    tol: f64,
) -> Result<DVector<f64>, String> {
    let n = q.len();
    let r = super::ipm::solve(
        p,
        q,
        a,
        b,
        &DMatrix::zeros(0, n),
        &DVector::zeros(0),
        tol,
        MAX_ITER,
    )
    .map(|s| s.x);
    #[cfg(test)]
    record::push(p, q, a, b, tol, &r);
    r
}

/// In tests: every problem [`qp_ineq`] solves on this thread while recording is on,
/// with its answer, so that tests can solve them again with Clarabel.
#[cfg(test)]
#[cfg_attr(not(feature = "reference"), allow(dead_code))]
pub(crate) mod record {
    use nalgebra::{DMatrix, DVector};
    use std::cell::RefCell;

    /// One recorded problem and the in-house answer.
    pub(crate) struct Recorded {
        pub p: Option<DMatrix<f64>>,
        pub q: DVector<f64>,
        pub a: DMatrix<f64>,
        pub b: DVector<f64>,
        pub tol: f64,
        pub x: Result<DVector<f64>, String>,
    }

    thread_local! {
        static LOG: RefCell<Option<Vec<Recorded>>> = const { RefCell::new(None) };
    }

    pub(crate) fn start() {
        LOG.with(|l| *l.borrow_mut() = Some(Vec::new()));
    }

    pub(crate) fn take() -> Vec<Recorded> {
        LOG.with(|l| l.borrow_mut().take().unwrap_or_default())
    }

    pub(super) fn push(
        p: Option<&DMatrix<f64>>,
        q: &DVector<f64>,
        a: &DMatrix<f64>,
        b: &DVector<f64>,
        tol: f64,
        x: &Result<DVector<f64>, String>,
    ) {
        LOG.with(|l| {
            if let Some(v) = l.borrow_mut().as_mut() {
                v.push(Recorded {
                    p: p.cloned(),
                    q: q.clone(),
                    a: a.clone(),
                    b: b.clone(),
                    tol,
                    x: x.clone(),
                });
            }
        });
    }
}

#[cfg(all(test, feature = "reference"))]
mod tests {
    use super::*;
    use clarabel::solver::{
        DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
    };

    /// What `qp_ineq` did before the in-house method: Clarabel, same tolerances.
    fn clarabel_qp(
        p: Option<&DMatrix<f64>>,
        q: &DVector<f64>,
        a: &DMatrix<f64>,
        b: &DVector<f64>,
        tol: f64,
    ) -> Result<DVector<f64>, String> {
        let n = q.len();
        let pc = dense_to_csc(&p.cloned().unwrap_or_else(|| DMatrix::zeros(n, n)), true);
        let acsc = dense_to_csc(a, false);
        let bv: Vec<f64> = b.iter().copied().collect();
        let qv: Vec<f64> = q.iter().copied().collect();
        let cones = [NonnegativeConeT(a.nrows())];
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .tol_gap_abs(tol)
            .tol_gap_rel(tol)
            .tol_feas(tol)
            .max_iter(400)
            .build()
            .map_err(|e| e.to_string())?;
        let mut solver = DefaultSolver::new(&pc, &qv, &acsc, &bv, &cones, settings)
            .map_err(|e| e.to_string())?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved => Ok(DVector::from_column_slice(&solver.solution.x)),
            s => Err(format!("{s:?}")),
        }
    }

    fn objective(p: Option<&DMatrix<f64>>, q: &DVector<f64>, x: &DVector<f64>) -> f64 {
        q.dot(x) + p.map_or(0.0, |p| 0.5 * x.dot(&(p * x)))
    }

    /// The stated agreement: objectives within 1e-7 relative (the solvers stop at a
    /// 1e-10 gap and feasibility; the rest is the conditioning of the problems).
    const AGREE: f64 = 1e-7;

    fn compare(
        p: Option<&DMatrix<f64>>,
        q: &DVector<f64>,
        a: &DMatrix<f64>,
        b: &DVector<f64>,
        tol: f64,
        ours: &Result<DVector<f64>, String>,
        what: &str,
    ) -> bool {
        let theirs = clarabel_qp(p, q, a, b, tol);
        match (ours, &theirs) {
            (Ok(x), Ok(xc)) => {
                let (o, oc) = (objective(p, q, x), objective(p, q, xc));
                let viol = (a * x - b).max().max(0.0);
                assert!(
                    (o - oc).abs() <= AGREE * (1.0 + oc.abs()),
                    "{what}: objective {o} vs Clarabel {oc}"
                );
                assert!(viol <= 1e-8 * (1.0 + b.amax()), "{what}: violation {viol}");
                true
            }
            (Err(_), Err(_)) => false,
            (Ok(_), Err(e)) => {
                // Clarabel failing where we succeed is fine if ours is truly optimal;
                // count it and let the caller decide.
                eprintln!("{what}: Clarabel {e}, in-house solved");
                false
            }
            (Err(e), Ok(_)) => {
                // The problem, for replaying (rows of A | b, then q, then P's rows).
                let path = std::env::temp_dir().join(format!(
                    "ipm_failed_{}.txt",
                    what.replace(|c: char| !c.is_ascii_alphanumeric(), "_")
                ));
                let mut s = format!("{} {} {}\n", a.nrows(), a.ncols(), p.is_some());
                for i in 0..a.nrows() {
                    let row: Vec<String> = a.row(i).iter().map(|v| format!("{v:e}")).collect();
                    s += &format!("{} {:e}\n", row.join(" "), b[i]);
                }
                let qs: Vec<String> = q.iter().map(|v| format!("{v:e}")).collect();
                s += &(qs.join(" ") + "\n");
                if let Some(p) = p {
                    for i in 0..p.nrows() {
                        let row: Vec<String> = p.row(i).iter().map(|v| format!("{v:e}")).collect();
                        s += &(row.join(" ") + "\n");
                    }
                }
                let _ = std::fs::write(&path, s);
                FAILED.with(|f| {
                    f.borrow_mut().push(format!(
                        "{what}: in-house failed ({e}) where Clarabel solved (problem in {})",
                        path.display()
                    ))
                });
                false
            }
        }
    }

    thread_local! {
        static FAILED: std::cell::RefCell<Vec<String>> = const { std::cell::RefCell::new(Vec::new()) };
    }

    fn assert_none_failed() {
        let f = FAILED.with(|f| f.take());
        assert!(f.is_empty(), "{}", f.join("\n"));
    }

    /// A small deterministic generator (no dependency on `rand`).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
        }
    }

    #[test]
    fn random_feasible_lps_and_qps_agree_with_clarabel() {
        let mut rng = Lcg(17);
        let mut solved = 0;
        for case in 0..120 {
            let n = 2 + case % 9;
            let m = n + 1 + (case * 7) % 40;
            let a = DMatrix::from_fn(m, n, |_, _| rng.next());
            // Feasible: an interior point x0; bounded: a box.
            let x0 = DVector::from_fn(n, |_, _| rng.next());
            let mut b = &a * &x0 + DVector::from_fn(m, |_, _| rng.next().abs() + 1e-3);
            // Some degenerate rows (active at x0 exactly: a vertex shared by many).
            for i in 0..m / 5 {
                b[i] = (a.row(i) * &x0)[0];
            }
            let mut ab = DMatrix::zeros(m + 2 * n, n);
            ab.rows_mut(0, m).copy_from(&a);
            let mut bb = DVector::zeros(m + 2 * n);
            bb.rows_mut(0, m).copy_from(&b);
            for j in 0..n {
                ab[(m + 2 * j, j)] = 1.0;
                ab[(m + 2 * j + 1, j)] = -1.0;
                bb[m + 2 * j] = 3.0;
                bb[m + 2 * j + 1] = 3.0;
            }
            let q = DVector::from_fn(n, |_, _| rng.next());
            let p = if case % 2 == 1 {
                let l = DMatrix::from_fn(n, n, |_, _| rng.next());
                // Semidefinite for some: rank n - 1.
                let l = if case % 4 == 1 { l.remove_column(0) } else { l };
                Some(&l * l.transpose())
            } else {
                None
            };
            let ours = qp_ineq(p.as_ref(), &q, &ab, &bb, LP_TOL);
            if compare(
                p.as_ref(),
                &q,
                &ab,
                &bb,
                LP_TOL,
                &ours,
                &format!("case {case}"),
            ) {
                solved += 1;
            }
        }
        assert_none_failed();
        assert!(solved >= 110, "only {solved} of 120 compared");
    }

    /// Every LP and QP the invariant-set, tracking and sanity constructions solve on the
    /// examples, solved again by Clarabel.
    #[test]
    fn example_problems_agree_with_clarabel() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
        let mut specs: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
            .collect();
        specs.sort();
        let (mut total, mut compared) = (0, 0);
        for spec in &specs {
            record::start();
            let compiled = crate::pipeline::compile_file(spec);
            let log = record::take();
            assert!(compiled.is_ok(), "{}", spec.display());
            for (k, r) in log.iter().enumerate() {
                total += 1;
                let what = format!("{} problem {k}", spec.display());
                if compare(r.p.as_ref(), &r.q, &r.a, &r.b, r.tol, &r.x, &what) {
                    compared += 1;
                }
            }
        }
        eprintln!("{compared} of {total} example problems compared");
        assert_none_failed();
        assert!(
            total > 50 && compared * 10 >= total * 9,
            "{compared} of {total}"
        );
    }
}
