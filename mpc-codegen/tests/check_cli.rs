//! `mpc-gen check` on the bundled examples: exit status, the JSON keys of REFERENCE §3, and
//! the reported P, K and K_N against computations written independently here (a
//! plain Riccati iteration and the condensed batch least-squares problem).

use nalgebra::DMatrix;
use serde_json::Value;
use std::process::Command;

use crate::common;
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
            mpc_codegen::spec::read_bytes_in(&std::fs::read(&spec).expect("spec"), spec.parent())
                .expect("valid");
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

/// The stabilising prediction covariance of the Kalman filter by the plain Riccati
/// recursion `P <- Aa P Aa' - Aa P Ca' (Ca P Ca' + Rn)^-1 Ca P Aa' + Qn` from `P = Qn`,
/// until the relative change is below 1e-14; and the filter gain
/// `L = P Ca' (Ca P Ca' + Rn)^-1`.
fn kalman_iteration(
    aa: &DMatrix<f64>,
    ca: &DMatrix<f64>,
    qn: &DMatrix<f64>,
    rn: &DMatrix<f64>,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut pp = qn.clone();
    let mut converged = false;
    for _ in 0..200_000 {
        let s = ca * &pp * ca.transpose() + rn;
        let g = s
            .lu()
            .solve(&(ca * &pp * aa.transpose()))
            .expect("S invertible");
        let next = aa * &pp * aa.transpose() - aa * &pp * ca.transpose() * g + qn;
        let next = (&next + next.transpose()) * 0.5;
        let change = (&next - &pp).norm() / next.norm();
        pp = next;
        if change < 1e-14 {
            converged = true;
            break;
        }
    }
    assert!(converged, "the Kalman iteration converges");
    let s = ca * &pp * ca.transpose() + rn;
    let l = &pp * ca.transpose() * s.try_inverse().expect("S invertible");
    (pp, l)
}

/// `[[A, Bd], [0, I]]` and `[C, Cd]`.
fn augmented(
    a: &DMatrix<f64>,
    bd: &DMatrix<f64>,
    c: &DMatrix<f64>,
    cd: &DMatrix<f64>,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, nd, p) = (a.nrows(), bd.ncols(), c.nrows());
    let aa = DMatrix::from_fn(n + nd, n + nd, |i, j| match (i < n, j < n) {
        (true, true) => a[(i, j)],
        (true, false) => bd[(i, j - n)],
        (false, true) => 0.0,
        (false, false) => f64::from(u8::from(i == j)),
    });
    let ca = DMatrix::from_fn(
        p,
        n + nd,
        |i, j| if j < n { c[(i, j)] } else { cd[(i, j - n)] },
    );
    (aa, ca)
}

/// `check --json` of spec text written to a temporary file.
fn check_json(name: &str, text: &str) -> Value {
    let exe = env!("CARGO_BIN_EXE_mpc-gen");
    let dir = std::env::temp_dir().join(format!("mpc-gen-check-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(format!("{name}.yaml"));
    std::fs::write(&path, text).expect("spec written");
    let out = Command::new(exe)
        .args(["check", "--json"])
        .arg(&path)
        .output()
        .expect("runs");
    let text_out = Command::new(exe)
        .arg("check")
        .arg(&path)
        .output()
        .expect("runs");
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{name}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = String::from_utf8_lossy(&text_out.stdout);
    assert!(
        report.contains("\nestimator "),
        "{name}: text report has the estimator section"
    );
    assert!(report.contains("L, filter gain"), "{name}");
    serde_json::from_slice(&out.stdout).expect("one JSON object on stdout")
}

#[test]
fn check_json_estimator_matches_an_independent_kalman_iteration() {
    // Two outputs with output disturbances (nd = p = 2), a full Rn and measured
    // disturbances.
    let spec_output = "name: est_output
A: [[0.95, 0.1, 0.0], [0.0, 0.9, 0.2], [0.0, -0.1, 0.8]]
B: [[0.0], [0.1], [0.5]]
C: [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
Q: {diag: [1.0, 0.1, 0.1]}
R: 0.1
N: 8
estimator:
  disturbance: output
  Qn: {diag: [1.0e-3, 2.0e-3, 1.0e-3, 1.0e-2, 5.0e-3]}
  Rn: [[1.0e-2, 2.0e-3], [2.0e-3, 2.0e-2]]
measured_disturbance:
  B: [[0.0], [0.3], [0.0]]
";
    // A continuous double integrator with an input disturbance: Bd is the discretised B.
    let spec_input = "name: est_input
dt: 0.1
continuous: true
A: [[0.0, 1.0], [0.0, 0.0]]
B: [[0.0], [1.0]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 0.1]}
R: 0.01
N: 10
estimator:
  disturbance: input
  Qn: 1.0e-3
  Rn: 1.0e-2
  x0: [0.5, 0.0]
";
    for (name, text, model) in [
        ("est_output", spec_output, "output"),
        ("est_input", spec_input, "input"),
    ] {
        let js = check_json(name, text);
        let est = &js["estimator"];
        assert!(est.is_object(), "{name}: estimator object");
        let raw = mpc_codegen::spec::read_bytes(text.as_bytes()).expect("valid spec");
        let re = raw.estimator.as_ref().expect("an estimator");
        let (a, b, c) = (mat(&js, "A_d"), mat(&js, "B_d"), raw.c.clone());
        let (n, m, p) = (a.nrows(), b.ncols(), c.nrows());
        let (bd, cd) = match model {
            "output" => (DMatrix::zeros(n, p), DMatrix::identity(p, p)),
            _ => (b.clone(), DMatrix::zeros(p, m)),
        };
        let nd = bd.ncols();
        assert_eq!(est["nd"].as_u64(), Some(nd as u64), "{name}: nd");
        assert_eq!(est["model"].as_str(), Some(model), "{name}: model");
        assert_eq!(est["augmented_detectable"], Value::Bool(true), "{name}");
        assert_eq!(est["offset_free"], Value::Bool(nd == p), "{name}");
        let (aa, ca) = augmented(&a, &bd, &c, &cd);
        let (pp_ref, l_ref) = kalman_iteration(&aa, &ca, &re.qn, &re.rn);
        let (pp, l) = (mat(est, "Pp"), mat(est, "L"));
        assert_eq!(pp.shape(), (n + nd, n + nd), "{name}: Pp shape");
        assert_eq!(l.shape(), (n + nd, p), "{name}: L shape");
        assert!(
            rel(&pp, &pp_ref) < 1e-9,
            "{name}: Pp differs from the Kalman iteration by {:e}",
            rel(&pp, &pp_ref)
        );
        assert!(
            rel(&l, &l_ref) < 1e-9,
            "{name}: L differs from the Kalman iteration by {:e}",
            rel(&l, &l_ref)
        );
        // eig_estimator: the eigenvalues of Aa - L Ca Aa, as [re, im] pairs.
        let eig = est["eig_estimator"].as_array().expect("a list of pairs");
        assert_eq!(
            eig.len(),
            n + nd,
            "{name}: one eigenvalue per augmented state"
        );
        let mut got: Vec<f64> = eig
            .iter()
            .map(|z| {
                let (re, im) = (z[0].as_f64().expect("re"), z[1].as_f64().expect("im"));
                re.hypot(im)
            })
            .collect();
        let f = &aa - &l_ref * &ca * &aa;
        let mut want: Vec<f64> = f.complex_eigenvalues().iter().map(|z| z.norm()).collect();
        got.sort_by(f64::total_cmp);
        want.sort_by(f64::total_cmp);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-7, "{name}: |λ| {g} vs {w}");
        }
        assert!(got.iter().all(|&r| r < 1.0), "{name}: the filter is stable");
        if name == "est_output" {
            assert_eq!(js["measured_disturbance"]["nv"].as_u64(), Some(1));
            assert_eq!(mat(&js["measured_disturbance"], "Bv").shape(), (3, 1));
        } else {
            assert!(js.get("measured_disturbance").is_none());
        }
    }
}

/// A small plant the tests below extend with constraints.
const PLANT: &str = "name: agree
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
";

/// `check` and generation on one spec: (check's exit code, generation's exit code,
/// check's stderr, generation's stderr).
fn check_and_generate(label: &str, text: &str) -> (Option<i32>, Option<i32>, String, String) {
    let exe = env!("CARGO_BIN_EXE_mpc-gen");
    let dir = std::env::temp_dir().join(format!("mpc-gen-agree-{}-{label}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let spec = dir.join("spec.yaml");
    std::fs::write(&spec, text).expect("spec written");
    let check = Command::new(exe)
        .arg("check")
        .arg(&spec)
        .output()
        .expect("runs");
    let generate = Command::new(exe)
        .arg(&spec)
        .arg("-o")
        .arg(dir.join("out"))
        .args(["--lang", "rust,c"])
        .output()
        .expect("runs");
    let _ = std::fs::remove_dir_all(&dir);
    (
        check.status.code(),
        generate.status.code(),
        String::from_utf8_lossy(&check.stderr).into_owned(),
        String::from_utf8_lossy(&generate.stderr).into_owned(),
    )
}

/// Issue 14, item 6: one pipeline decides. Values that the QP routine cannot carry
/// (a finite bound beyond its range, soft weights of 1e±300, an f32 controller whose
/// setpoint or model overflows a float) are refused by `check` exactly when
/// generation refuses them, at the same key with its line.
#[test]
fn check_and_generation_give_the_same_verdict() {
    let cases: Vec<(&str, String, Option<&str>)> = vec![
        (
            "u_1e101",
            format!("{PLANT}constraints:\n  u: {{max: [1e101]}}\n"),
            Some("constraints.u.max[0] (line 9"),
        ),
        (
            "x_min_huge",
            format!("{PLANT}constraints:\n  x: {{min: [-1e40, -.inf]}}\n"),
            Some("constraints.x.min[0] (line 9"),
        ),
        (
            "poly_q_huge",
            format!("{PLANT}constraints:\n  x: {{P: [[1.0, 0.0]], q: [1e200]}}\n"),
            Some("constraints.x.q[0] (line 9"),
        ),
        (
            "soft_1e300",
            format!("{PLANT}constraints:\n  y: {{max: [1.0]}}\n  soft: {{y: 1e300}}\n"),
            Some("constraints.soft.y (line 10"),
        ),
        (
            "soft_1e-300",
            format!("{PLANT}constraints:\n  y: {{max: [1.0]}}\n  soft: {{y: 1e-300}}\n"),
            Some("constraints.soft.y (line 10"),
        ),
        (
            "f32_setpoint",
            format!("{PLANT}codegen: {{scalar: f32}}\ntrajectory: {{points: [[0.0], [1e39]]}}\n"),
            Some("trajectory.points"),
        ),
        (
            "f32_bound_ok",
            format!(
                "{PLANT}codegen: {{scalar: f32}}\nconstraints:\n  u: {{min: -1e12, max: 1e12}}\n"
            ),
            None,
        ),
        (
            "bound_at_limit",
            format!(
                "{PLANT}constraints:\n  u: {{min: -1e12, max: 1e12}}\n  x: {{max: [1e12, 1e12]}}\n"
            ),
            None,
        ),
        (
            "soft_at_limits",
            format!("{PLANT}constraints:\n  y: {{max: [1.0]}}\n  soft: {{y: 1e12}}\n"),
            None,
        ),
        ("plain", PLANT.to_owned(), None),
    ];
    let mut failures = Vec::new();
    for (label, text, key) in &cases {
        let (c, g, cerr, gerr) = check_and_generate(label, text);
        let verdict = |code: Option<i32>| code == Some(0);
        if verdict(c) != verdict(g) {
            failures.push(format!(
                "{label}: check exit {c:?} but generation exit {g:?}:\n{cerr}\n{gerr}"
            ));
            continue;
        }
        match key {
            Some(k) => {
                if verdict(c) {
                    failures.push(format!("{label}: accepted, expected a refusal at {k}"));
                }
                for (what, err) in [("check", &cerr), ("generation", &gerr)] {
                    if !err.contains(k) {
                        failures.push(format!("{label}: {what} does not name {k}: {err}"));
                    }
                    if err.contains("panicked") || err.contains("baked array `") && !err.contains(k)
                    {
                        failures.push(format!("{label}: {what}: {err}"));
                    }
                }
            }
            None => {
                if !verdict(c) {
                    failures.push(format!("{label}: refused: {cerr}"));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Issue 14, item 7: the row limit counts the groups that are present. A spec with
/// `constraints: {}` has no rows (as without the key), input bounds alone give 2 m N
/// rows, and the count the front end checks is the QP's, row for row, except for an
/// invariant terminal set, where it is within a factor of 4.
#[test]
fn row_estimate_counts_only_present_groups_and_matches_the_qp() {
    use mpc_codegen::spec::schema::{MAX_QP_ROWS, estimated_rows};
    let big_a = |n: usize| {
        let rows: Vec<String> = (0..n)
            .map(|i| {
                let row: Vec<&str> = (0..n).map(|j| if i == j { "0.5" } else { "0.0" }).collect();
                format!("[{}]", row.join(", "))
            })
            .collect();
        let b: Vec<String> = (0..n).map(|_| "[1.0]".to_owned()).collect();
        let c: Vec<&str> = (0..n).map(|j| if j == 0 { "1.0" } else { "0.0" }).collect();
        format!(
            "name: rows\nA: [{}]\nB: [{}]\nC: [[{}]]\nQ: 1.0\nR: 1.0\n",
            rows.join(", "),
            b.join(", "),
            c.join(", ")
        )
    };
    // n = 100, m = 1, N = 300: no rows with or without an empty constraints key.
    let base = big_a(100) + "N: 300\n";
    for extra in ["", "constraints: {}\n", "constraints:\n"] {
        let text = format!("{base}{extra}");
        let raw = mpc_codegen::spec::read_bytes(text.as_bytes())
            .unwrap_or_else(|e| panic!("{extra:?}: {e}"));
        assert_eq!(
            estimated_rows(&raw.constraints, 100, 300).total,
            0,
            "{extra:?}"
        );
    }
    // Input bounds only, N = 199: 398 rows, far below the limit.
    let text = "name: rows\nA: 1.0\nB: [[1.0]]\nC: [[1.0]]\nQ: 1.0\nR: 1.0\nN: 199\nconstraints:\n  u: {min: -1, max: 1}\n";
    let compiled = mpc_codegen::pipeline::compile_bytes(text.as_bytes()).expect("accepted");
    assert_eq!(compiled.qp.n_ineq() + compiled.qp.n_eq(), 398);
    // Over the limit: still refused, with the count.
    let text = format!(
        "{}N: 1000\nconstraints:\n  x: {{min: -1, max: 1}}\n",
        big_a(30)
    );
    let e = mpc_codegen::spec::load_bytes(text.as_bytes()).expect_err("60 000 rows");
    assert!(e.to_string().contains("about 60000 constraint rows"), "{e}");
    const { assert!(60_000 > MAX_QP_ROWS) };
    // The estimate against the QP on every example and on variants of one.
    let mut specs: Vec<(String, String)> = examples()
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p).expect("readable example");
            (p.display().to_string(), text)
        })
        .collect();
    for (label, cons) in [
        (
            "soft",
            "constraints:\n  x: {min: [-1, -.inf], max: [1, 2]}\n  y: {max: [3]}\n  soft: {x: 100.0, y: 10.0}\n",
        ),
        (
            "poly",
            "constraints:\n  x: {P: [[1.0, 1.0], [1.0, -1.0]], q: [1.0, .inf]}\n  terminal: {P: [[1.0, 0.0]], q: [0.5]}\n",
        ),
        (
            "equality",
            "constraints:\n  du: {min: -0.5, max: 0.5}\n  terminal: equality\n",
        ),
        (
            "invariant",
            "constraints:\n  u: {min: -1, max: 1}\n  x: {min: [-5, -2], max: [5, 2]}\n  terminal: invariant\n",
        ),
    ] {
        specs.push((label.into(), format!("{PLANT}{cons}")));
    }
    // The examples' data files are found in their folder.
    let folder = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    for (label, text) in specs {
        let raw = mpc_codegen::spec::read_bytes_in(text.as_bytes(), Some(&folder)).expect("reads");
        let est = estimated_rows(&raw.constraints, raw.a.nrows(), raw.horizon);
        let c = mpc_codegen::pipeline::compile_bytes_in(text.as_bytes(), Some(&folder))
            .expect("compiles");
        let actual = c.qp.n_ineq() + c.qp.n_eq();
        if matches!(
            raw.constraints.terminal,
            mpc_codegen::problem::Terminal::Invariant | mpc_codegen::problem::Terminal::Tracking(_)
        ) {
            assert!(
                actual <= 4 * est.total && est.total <= 4 * actual.max(1),
                "{label}: estimate {} against {actual} rows",
                est.total
            );
        } else {
            assert_eq!(est.total, actual, "{label}: estimate against the QP's rows");
        }
    }
}

/// Issue 14, item 16: the YAML node budget keeps the promised limits: 100 000
/// trajectory points of two outputs (300 000 nodes) are read, not refused as "not
/// valid YAML".
#[test]
fn the_node_budget_admits_the_trajectory_limit() {
    let exe = env!("CARGO_BIN_EXE_mpc-gen");
    let points = vec!["[0, 0]"; mpc_codegen::spec::schema::MAX_TRAJECTORY_POINTS].join(",");
    let text = format!(
        "name: long_traj\nA: [[1.0, 0.1], [0.0, 1.0]]\nB: [[0.0], [0.1]]\nC: [[1.0, 0.0], [0.0, 1.0]]\nQ: 1.0\nR: 1.0\nN: 5\ntrajectory: {{points: [{points}]}}\n"
    );
    let path = std::env::temp_dir().join(format!("mpc-gen-long-{}.yaml", std::process::id()));
    std::fs::write(&path, text).expect("written");
    let out = Command::new(exe)
        .arg("check")
        .arg(&path)
        .output()
        .expect("runs");
    let _ = std::fs::remove_file(&path);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `check --json` of a tracking spec (REFERENCE §6): the `tracking` object's θ_s
/// dimension and manifold basis against an SVD of `[A_d - I, B_d]` done here, the
/// invariant set's rows and t*, and, for a one-dimensional θ_s, the admissible output
/// range recomputed from the spec's bounds contracted by λ about the reported w_c
/// (each bound a'(x, u) <= b on the manifold (x, u) = M θ_s is an interval of θ_s).
/// The readable report prints the same figures.
#[test]
fn check_json_reports_the_tracking_data() {
    let exe = env!("CARGO_BIN_EXE_mpc-gen");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    let quad = std::fs::read_to_string(root.join("quadcopter.yaml"))
        .expect("example")
        .replace("trajectory:", "  terminal: tracking\ntrajectory:");
    let dir = std::env::temp_dir().join(format!("mpc-gen-check-tracking-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let quad_path = dir.join("quadcopter_tracking.yaml");
    std::fs::write(&quad_path, &quad).expect("spec written");
    // (spec, expected admissible output range per output when θ_s is one-dimensional)
    let cases = [
        (root.join("tracking_jump.yaml"), Some(vec![(-4.95, 4.95)])),
        (
            root.join("tracking_unreachable.yaml"),
            Some(vec![(-0.99, 0.99)]),
        ),
        (quad_path.clone(), None),
    ];
    for (spec, want_range) in cases {
        let label = spec.display().to_string();
        let out = Command::new(exe)
            .args(["check", "--json"])
            .arg(&spec)
            .output()
            .expect("runs");
        assert_eq!(out.status.code(), Some(0), "{label}");
        let js: Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
        let t = &js["tracking"];
        assert!(t.is_object(), "{label}: no tracking object");
        let raw = mpc_codegen::spec::read_bytes(&std::fs::read(&spec).expect("spec")).expect("ok");
        let (a, b) = (mat(&js, "A_d"), mat(&js, "B_d"));
        let (n, m) = (a.nrows(), b.ncols());
        // θ_s dimension: n + m minus the rank of [A - I, B].
        let mut x = DMatrix::zeros(n, n + m);
        x.view_mut((0, 0), (n, n))
            .copy_from(&(&a - DMatrix::identity(n, n)));
        x.view_mut((0, n), (n, m)).copy_from(&b);
        let sv = x.clone().svd(false, false).singular_values;
        let smax = sv.iter().fold(0.0f64, |a, v| a.max(*v));
        let rank = sv.iter().filter(|&&s| s > 1e-9 * smax.max(1.0)).count();
        let ns = t["theta_s_dim"].as_u64().expect("theta_s_dim") as usize;
        assert_eq!(ns, n + m - rank, "{label}");
        // The basis: (n + m) × ns, orthonormal, in the null space of [A - I, B].
        let basis = mat(t, "manifold_basis");
        assert_eq!(basis.shape(), (n + m, ns), "{label}");
        let gram = basis.transpose() * &basis;
        assert!(
            rel(&gram, &DMatrix::identity(ns, ns)) < 1e-9,
            "{label}: M'M = {gram}"
        );
        let resid = (&x * &basis).amax();
        assert!(resid < 1e-9, "{label}: [A - I, B] M = {resid}");
        // The invariant set for tracking.
        assert_eq!(t["terminal_form"], "invariant", "{label}");
        let set = &t["invariant_set"];
        let rows = set["rows"].as_u64().expect("rows");
        let tstar = set["determination_index"].as_u64().expect("t*");
        assert!(rows > 0 && tstar >= 1, "{label}: {set}");
        assert!(
            set["base_rows"].as_u64().expect("base rows") <= rows,
            "{label}"
        );
        let range = t["output_range"].as_array().expect("output_range");
        assert_eq!(range.len(), raw.c.nrows(), "{label}");
        let lambda = t["contraction"].as_f64().expect("λ");
        assert!(lambda > 0.0 && lambda < 1.0, "{label}");
        if let Some(want) = want_range {
            assert_eq!(ns, 1, "{label}");
            let wc = t["centre"][0].as_f64().expect("w_c");
            // Every bound a'(x, u) <= b as s θ <= b, s = a'M, contracted about w_c.
            let col = basis.column(0).into_owned();
            let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
            let mut bound = |s: f64, bnd: f64| {
                if !bnd.is_finite() || s.abs() < 1e-12 {
                    return;
                }
                let bt = bnd - (1.0 - lambda) * (bnd - s * wc);
                if s > 0.0 {
                    hi = hi.min(bt / s);
                } else {
                    lo = lo.max(bt / s);
                }
            };
            let cons = &raw.constraints;
            for (group, off, len) in [(&cons.x, 0, n), (&cons.u, n, m)] {
                if let Some(g) = group {
                    for i in 0..len {
                        bound(col[off + i], g.max[i]);
                        bound(-col[off + i], -g.min[i]);
                    }
                }
            }
            assert!(
                raw.constraints.y.is_none(),
                "{label}: the test reads x and u bounds"
            );
            for (i, (wlo, whi)) in want.iter().enumerate() {
                // ys = C xs + D us on the manifold.
                let gain: f64 = (0..n).map(|j| raw.c[(i, j)] * col[j]).sum::<f64>()
                    + (0..m).map(|j| raw.d[(i, j)] * col[n + j]).sum::<f64>();
                let (a1, a2) = (gain * lo, gain * hi);
                let (ylo, yhi) = (a1.min(a2), a1.max(a2));
                let (rlo, rhi) = (
                    range[i][0].as_f64().expect("finite"),
                    range[i][1].as_f64().expect("finite"),
                );
                assert!(
                    (rlo - ylo).abs() < 1e-6 && (rhi - yhi).abs() < 1e-6,
                    "{label}: y{i} range [{rlo}, {rhi}], recomputed [{ylo}, {yhi}]"
                );
                assert!(
                    (ylo - wlo).abs() < 1e-6 && (yhi - whi).abs() < 1e-6,
                    "{label}: y{i} range [{ylo}, {yhi}], expected [{wlo}, {whi}]"
                );
            }
        } else {
            // Unbounded directions print null, bounded ends numbers (the quadcopter's
            // altitude has its floor, its x, y positions and yaw are free).
            assert!(
                range.iter().any(|r| r[0].is_null() && r[1].is_null()),
                "{label}"
            );
            assert!(range.iter().any(|r| r[0].is_f64()), "{label}");
        }
        // The readable report has the same figures.
        let text = Command::new(exe)
            .arg("check")
            .arg(&spec)
            .output()
            .expect("runs");
        let text = String::from_utf8_lossy(&text.stdout);
        for want in [
            format!("artificial steady state θ_s of dimension {ns}"),
            format!("t* = {tstar}, {rows} rows"),
            // With the spec's names where it gives them (the quadcopter names its outputs).
            if label.contains("quadcopter") {
                String::from("admissible steady output y0 (x position) in [")
            } else {
                String::from("admissible steady output y0 in [")
            },
        ] {
            assert!(text.contains(&want), "{label}: no {want:?} in\n{text}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
