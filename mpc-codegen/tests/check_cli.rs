//! `mpc-gen check` on the bundled examples: exit status, the JSON keys of SPEC §3, and
//! the reported P, K and K_N against computations written independently here (a
//! plain Riccati iteration and the condensed batch least-squares problem).

use nalgebra::DMatrix;
use serde_json::Value;
use std::process::Command;

mod common;
use common::examples;

fn mat(v: &Value, key: &str) -> DMatrix<f64> {
    let rows = v[key]
        .as_array()
        .unwrap_or_else(|| panic!("{key} is a list of rows"));
    let r = rows.len();
    let c = rows
        .first()
        .and_then(|x| x.as_array())
        .map_or(0, |x| x.len());
    DMatrix::from_fn(r, c, |i, j| rows[i][j].as_f64().expect("finite number"))
}

fn rel(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    (a - b).iter().map(|x| x.abs()).fold(0.0, f64::max)
        / b.iter().map(|x| x.abs()).fold(1.0, f64::max)
}

/// u_0 = K_N x + K_N_uprev u(-1) from the stacked (condensed) problem, solved densely.
fn batch_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    s: &DMatrix<f64>,
    p: &DMatrix<f64>,
    n: usize,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let (nx, nu) = (a.nrows(), b.ncols());
    // X = Phi x0 + Gam U, X = (x_1..x_N)
    let mut phi = DMatrix::zeros(nx * n, nx);
    let mut gam = DMatrix::zeros(nx * n, nu * n);
    let mut ak = DMatrix::identity(nx, nx);
    for i in 0..n {
        ak = a * &ak;
        phi.view_mut((i * nx, 0), (nx, nx)).copy_from(&ak);
        for j in 0..=i {
            let blk = a.pow((i - j) as u32) * b;
            gam.view_mut((i * nx, j * nu), (nx, nu)).copy_from(&blk);
        }
    }
    let mut qt = DMatrix::zeros(nx * n, nx * n);
    for i in 0..n {
        let w = if i + 1 == n { p } else { q };
        qt.view_mut((i * nx, i * nx), (nx, nx)).copy_from(w);
    }
    // move differences D U - E u_prev
    let mut dm = DMatrix::zeros(nu * n, nu * n);
    let mut em = DMatrix::zeros(nu * n, nu);
    for i in 0..n {
        dm.view_mut((i * nu, i * nu), (nu, nu)).fill_with_identity();
        if i > 0 {
            dm.view_mut((i * nu, (i - 1) * nu), (nu, nu))
                .copy_from(&(-DMatrix::identity(nu, nu)));
        } else {
            em.view_mut((0, 0), (nu, nu)).fill_with_identity();
        }
    }
    let mut rt = DMatrix::zeros(nu * n, nu * n);
    let mut st = DMatrix::zeros(nu * n, nu * n);
    for i in 0..n {
        rt.view_mut((i * nu, i * nu), (nu, nu)).copy_from(r);
        st.view_mut((i * nu, i * nu), (nu, nu)).copy_from(s);
    }
    let h = gam.transpose() * &qt * &gam + &rt + dm.transpose() * &st * &dm;
    let fx = gam.transpose() * &qt * &phi;
    let fu = -(dm.transpose() * &st * &em);
    let chol = h.cholesky().expect("H > 0");
    let kx = -chol.solve(&fx);
    let ku = -chol.solve(&fu);
    (kx.rows(0, nu).into_owned(), ku.rows(0, nu).into_owned())
}

#[test]
fn check_json_on_every_example_matches_independent_gains() {
    let exe = env!("CARGO_BIN_EXE_mpc-gen");
    for spec in examples() {
        let text = Command::new(exe)
            .arg("check")
            .arg(&spec)
            .output()
            .expect("runs");
        assert_eq!(
            text.status.code(),
            Some(0),
            "{}: {}",
            spec.display(),
            String::from_utf8_lossy(&text.stderr)
        );
        assert!(String::from_utf8_lossy(&text.stdout).contains("ok: the spec can be compiled"));
        let out = Command::new(exe)
            .args(["check", "--json"])
            .arg(&spec)
            .output()
            .expect("runs");
        assert_eq!(out.status.code(), Some(0), "{}", spec.display());
        let js: Value = serde_json::from_slice(&out.stdout).expect("one JSON object on stdout");
        for key in [
            "controllable",
            "stabilizable",
            "observable",
            "detectable",
            "cost_detectable",
        ] {
            assert!(js[key].is_boolean(), "{}: {key}", spec.display());
        }
        assert_eq!(js["stabilizable"], Value::Bool(true));
        assert_eq!(js["cost_detectable"], Value::Bool(true));
        let (a, b, p, k, kn, knu) = (
            mat(&js, "A_d"),
            mat(&js, "B_d"),
            mat(&js, "P"),
            mat(&js, "K"),
            mat(&js, "K_N"),
            mat(&js, "K_N_uprev"),
        );
        let (nx, nu) = (a.nrows(), b.ncols());
        // The weights as written (read by the front end; only the arithmetic below is independent).
        let raw =
            mpc_codegen::spec::read_bytes(&std::fs::read(&spec).expect("spec")).expect("valid");
        let (q, r, s, horizon) = (raw.q.clone(), raw.r.clone(), raw.s.clone(), raw.horizon);
        assert_eq!((q.nrows(), r.nrows()), (nx, nu));
        // P: plain Riccati iteration from Q, run to convergence.
        let mut pi = q.clone();
        for _ in 0..20_000 {
            let g = &r + b.transpose() * &pi * &b;
            let kk = g
                .clone()
                .lu()
                .solve(&(b.transpose() * &pi * &a))
                .expect("solvable");
            let next = &q + a.transpose() * &pi * &a - (a.transpose() * &pi * &b) * kk;
            let next = (&next + next.transpose()) * 0.5;
            let done = rel(&next, &pi) < 1e-15;
            pi = next;
            if done {
                break;
            }
        }
        assert!(
            rel(&p, &pi) < 1e-6,
            "{}: P differs from the Riccati iteration by {:e}",
            spec.display(),
            rel(&p, &pi)
        );
        let g = &r + b.transpose() * &pi * &b;
        let k_ref = -g.lu().solve(&(b.transpose() * &pi * &a)).expect("solvable");
        assert!(rel(&k, &k_ref) < 1e-6, "{}: K", spec.display());
        let (kn_ref, knu_ref) = batch_gain(&a, &b, &q, &r, &s, &p, horizon);
        assert!(
            rel(&kn, &kn_ref) < 1e-6,
            "{}: K_N off by {:e}",
            spec.display(),
            rel(&kn, &kn_ref)
        );
        assert!(rel(&knu, &knu_ref) < 1e-6, "{}: K_N_uprev", spec.display());
    }
}
