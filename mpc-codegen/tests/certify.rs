//! `mpc-gen certify` (REFERENCE §7): the certified worst-case iteration count is
//! attained (its worst point replays to it through the baked routine and the emitted
//! C), never exceeded (random points of Θ, the examples' closed loops run cold), and a
//! planted change of the pivot rule makes certificate and routine disagree.

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

use mpc_codegen::bake::bake;
use mpc_codegen::certify::{self, Options, PivotRule};
use mpc_codegen::emit::{self, Langs};
use mpc_codegen::engine::baked::BakedEngine;
use mpc_codegen::engine::compiled::{have_tool, optional_tool};
use mpc_codegen::pipeline::{self, Compiled};
use mpc_codegen::sim::simulate;

/// A double integrator with state and input bounds: small enough to certify in a
/// second, with infeasible corners, dependent adds and long paths.
const DI: &str = include_str!("certify_di.yaml");

fn compile(text: &str) -> Compiled {
    pipeline::compile_bytes(text.as_bytes()).expect("compiles")
}

/// A tiny deterministic generator (xorshift), uniform in [0, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `count` uniform points of Θ (entries that do not enter the routine at their centre,
/// the window as the controller is given it).
fn samples(c: &Compiled, bx: &certify::ParamBox, count: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = Rng(seed | 1);
    (0..count)
        .map(|_| {
            let mut th: Vec<f64> = (0..bx.lo.len())
                .map(|i| {
                    if bx.relevant[i] {
                        bx.lo[i] + (bx.hi[i] - bx.lo[i]) * rng.next()
                    } else {
                        0.5 * (bx.lo[i] + bx.hi[i])
                    }
                })
                .collect();
            certify::present_window(c, &mut th);
            th
        })
        .collect()
}

fn certify_all(c: &Compiled, rule: PivotRule) -> certify::Certificate {
    let opts = Options {
        rule,
        keep_regions: true,
        ..Options::default()
    };
    certify::certify(c, &opts).expect("certifies")
}

#[test]
fn the_worst_point_replays_and_no_sample_exceeds_the_certificate() {
    let c = compile(DI);
    let baked = bake(&c.qp, &c.problem).expect("bakes");
    let cert = certify_all(&c, PivotRule::MostViolated);
    assert!(cert.complete, "{cert:?}");
    assert!(
        cert.regions > 10,
        "a nontrivial partition: {}",
        cert.regions
    );
    assert!(cert.max_iterations >= 3, "{}", cert.max_iterations);
    assert_eq!(cert.model_warnings, 0);
    // Attained, iterations and factor updates alike.
    let (_, it, _) = certify::replay(&baked, &cert.worst_theta);
    assert_eq!(it as usize, cert.max_iterations);
    let (_, _, up) = certify::replay(&baked, &cert.worst_updates_theta);
    assert_eq!(up, cert.max_updates);
    // Every region's centre takes exactly the region's path length.
    let mut off = 0;
    for r in &cert.region_list {
        let (_, it, up) = certify::replay(&baked, &r.theta);
        // (Factor updates of a path that ends infeasible depend on rounding: see
        // `certify::NEG_DIRECTION`.)
        if it as usize != r.iterations || (up != r.updates && r.end != "infeasible") {
            eprintln!(
                "MISMATCH model {} {} {} r={:e} {:?} vs replay {it} {up}; theta {:?}",
                r.iterations, r.updates, r.end, r.radius, r.steps, r.theta
            );
            off += 1;
        }
    }
    assert_eq!(
        off, 0,
        "region centres that do not replay, of {}",
        cert.regions
    );
    // Never exceeded on 10 000 random points of Θ.
    let bx = &cert.param_box;
    let mut worst = 0;
    for th in samples(&c, bx, 10_000, 7) {
        let (st, it, up) = certify::replay(&baked, &th);
        assert!(
            it as usize <= cert.max_iterations && (st < 0 || up <= cert.max_updates),
            "{th:?}: {it} iterations, {up} updates > {} / {}",
            cert.max_iterations,
            cert.max_updates
        );
        worst = worst.max(it as usize);
    }
    assert!(worst >= 2, "the samples reach the constrained regions");
}

/// The exploration's LPs (the dual simplex from the parent's basis, which stops as
/// soon as its bound shows a region empty) lose no region: the primal method that
/// solves every LP from scratch finds the same paths, and the path of every sampled
/// point (the model followed at that point alone, no LP) is one of the regions' paths,
/// so the number of distinct sampled paths is a lower bound the count must meet.
#[test]
fn the_lps_lose_no_region_against_the_primal_method_and_sampled_paths() {
    use std::collections::BTreeSet;
    let c = compile(DI);
    let baked = bake(&c.qp, &c.problem).expect("bakes");
    let dual = certify_all(&c, PivotRule::MostViolated);
    let primal = certify::certify(
        &c,
        &Options {
            lp: certify::LpMethod::Primal,
            keep_regions: true,
            ..Options::default()
        },
    )
    .expect("certifies");
    assert!(dual.complete && primal.complete);
    assert_eq!(dual.lp_fallbacks, 0, "no LP left to Clarabel");
    let paths = |cert: &certify::Certificate| -> BTreeSet<Vec<i64>> {
        cert.region_list.iter().map(|r| r.steps.clone()).collect()
    };
    let (pd, pp) = (paths(&dual), paths(&primal));
    assert_eq!(pd, pp, "the same paths by either LP method");
    assert_eq!(
        (dual.max_iterations, dual.max_updates),
        (primal.max_iterations, primal.max_updates)
    );
    let mut sampled = BTreeSet::new();
    for th in samples(&c, &dual.param_box, 400, 11) {
        let one = certify::certify(
            &c,
            &Options {
                point: Some(th.clone()),
                keep_regions: true,
                ..Options::default()
            },
        )
        .expect("follows the point");
        let r = &one.region_list[0];
        assert_eq!(
            certify::replay(&baked, &th).1 as usize,
            r.iterations,
            "{th:?}"
        );
        assert!(
            pd.contains(&r.steps),
            "{th:?}: path {:?} not explored",
            r.steps
        );
        sampled.insert(r.steps.clone());
    }
    eprintln!(
        "{} regions ({} paths; primal method {} regions), {} distinct paths among 400 samples; LPs {} vs {}",
        dual.regions,
        pd.len(),
        primal.regions,
        sampled.len(),
        dual.lps,
        primal.lps
    );
    assert!(sampled.len() >= 5, "the samples meet several paths");
    assert!(dual.regions >= sampled.len());
}

#[test]
fn a_planted_pivot_rule_disagrees_with_the_routine() {
    let c = compile(DI);
    let baked = bake(&c.qp, &c.problem).expect("bakes");
    let planted = certify_all(&c, PivotRule::FirstViolated);
    assert!(planted.complete);
    // Under the planted rule (first violated row instead of the most violated) the
    // certifier's regions are not the routine's: some centre replays differently.
    let off = planted
        .region_list
        .iter()
        .filter(|r| certify::replay(&baked, &r.theta).1 as usize != r.iterations)
        .count();
    assert!(off > 0, "the planted rule must be seen by the replay");
    let true_cert = certify_all(&c, PivotRule::MostViolated);
    assert_ne!(
        (planted.regions, planted.max_iterations, planted.max_updates),
        (
            true_cert.regions,
            true_cert.max_iterations,
            true_cert.max_updates
        )
    );
}

#[test]
fn an_unbounded_state_without_a_certify_box_is_a_located_error() {
    let text = "\
name: no_box
A: [[1.0, 1.0], [0.0, 1.0]]
B: [[0.5], [1.0]]
C: [[1.0, 0.0]]
Q: 1.0
R: 0.1
N: 4
constraints:
  u: {min: [-1.0], max: [1.0]}
  x: {min: [-.inf, -2.0], max: [.inf, 2.0]}
";
    let e = certify::certify(&compile(text), &Options::default()).expect_err("no box");
    let msg = e.to_string();
    assert!(msg.contains("certify.x") && msg.contains("x[0]"), "{msg}");
    // With a box it certifies; a box of the wrong length is a schema error.
    let boxed = format!("{text}certify:\n  x: {{min: [-3.0, -.inf], max: [3.0, .inf]}}\n");
    let cert = certify::certify(&compile(&boxed), &Options::default()).expect("boxed");
    assert!(cert.complete && cert.max_iterations >= 1);
    assert_eq!(cert.param_box.lo[0], -3.0);
    assert_eq!(cert.param_box.lo[1], -2.0);
    let bad = format!("{text}certify:\n  x: {{min: [-3.0], max: [3.0, 1.0]}}\n");
    let e = pipeline::compile_bytes(bad.as_bytes()).expect_err("length");
    assert!(e.to_string().contains("certify.x.min"), "{e}");
}

#[test]
fn a_region_limit_stops_with_a_lower_bound() {
    let c = compile(DI);
    let full = certify::certify(&c, &Options::default()).expect("full");
    let opts = Options {
        max_regions: 5,
        ..Options::default()
    };
    let part = certify::certify(&c, &opts).expect("part");
    assert!(!part.complete);
    assert_eq!(part.regions, 5);
    assert!(part.max_iterations <= full.max_iterations);
    // The regions found and not yet followed are disjoint and each holds one region
    // at least: explored + open is a lower bound on the partition's size.
    assert!(part.open >= 1, "{part:?}");
    assert!(
        part.regions + part.open <= full.regions,
        "{} + {} open > {}",
        part.regions,
        part.open,
        full.regions
    );
    assert_eq!(full.open, 0);
    // The lower bound is attained where reported.
    let baked = bake(&c.qp, &c.problem).expect("bakes");
    assert_eq!(
        certify::replay(&baked, &part.worst_theta).1 as usize,
        part.max_iterations
    );
    // The command line says so and exits 1.
    let dir = std::env::temp_dir().join(format!("mpc-certify-limit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let spec = dir.join("di.yaml");
    std::fs::write(&spec, DI).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_mpc-gen"))
        .args(["certify", "--json", "--max-regions", "5"])
        .arg(&spec)
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("lower bound") && err.contains("5 regions"),
        "{err}"
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["complete"], false);
    assert_eq!(v["regions"], 5);
    assert_eq!(v["regions_lower_bound"], 5 + part.open);
    // Without the limit: exit 0, the object of REFERENCE §7, and the regions file.
    let regions = dir.join("regions.json");
    let out = Command::new(env!("CARGO_BIN_EXE_mpc-gen"))
        .args(["certify", "--json", "--regions"])
        .arg(&regions)
        .arg(&spec)
        .output()
        .expect("runs");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["max_iterations"], full.max_iterations);
    assert_eq!(v["regions"], full.regions);
    assert!(v["seconds"].is_number() && v["box"].is_object());
    let wp = &v["worst_point"];
    assert_eq!(wp["x"].as_array().map(Vec::len), Some(2));
    assert_eq!(wp["u_prev"].as_array().map(Vec::len), Some(1));
    assert_eq!(wp["r"].as_array().map(Vec::len), Some(7));
    let rf: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&regions).unwrap()).expect("regions json");
    assert_eq!(rf["regions"].as_array().map(Vec::len), Some(full.regions));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The emitted C, `<name>_init`, `u_prev` set, one `<name>_step` per point (read from
/// stdin as x, u_prev, r): its `ws.iterations`, one a line.
/// Builds `main` (a driver reading one θ per line) with the emitted `NAME.c` in `dir`,
/// feeds it `points` and returns its output; removes `dir`.
fn run_driver(dir: &Path, name: &str, main: &str, flags: &[&str], points: &[Vec<f64>]) -> String {
    std::fs::write(dir.join("main.c"), main).unwrap();
    let exe = dir.join("driver");
    let st = Command::new("cc")
        .args(flags)
        .arg("-o")
        .arg(&exe)
        .arg(dir.join("main.c"))
        .arg(dir.join(format!("{name}.c")))
        .arg("-lm")
        .status()
        .expect("cc runs");
    assert!(st.success());
    let mut child = Command::new(&exe)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut input = String::new();
    for th in points {
        for v in th {
            input.push_str(&format!("{v:e} "));
        }
        input.push('\n');
    }
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let _ = std::fs::remove_dir_all(dir);
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn c_iterations(c: &Compiled, points: &[Vec<f64>]) -> Option<Vec<usize>> {
    if !optional_tool(have_tool("cc"), "cc", "the C replay of the worst point") {
        return None;
    }
    let pb = &c.problem;
    let (name, n, m, p, nh) = (&pb.name, pb.nx(), pb.nu(), pb.ny(), pb.horizon);
    let dir = std::env::temp_dir().join(format!("mpc-certify-c-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let files = emit::generate(
        c,
        Langs {
            rust: false,
            c: true,
        },
    )
    .expect("emits");
    for f in &files {
        std::fs::write(dir.join(&f.name), &f.contents).unwrap();
    }
    let upper = name.to_uppercase();
    let main = format!(
        "#include <stdio.h>\n#include <stdlib.h>\n#include \"{name}.h\"\n\
int main(void) {{\n  double v;\n  for (;;) {{\n    {name}_workspace ws;\n    {name}_real x[{n}], r[{w}], u[{m}];\n\
    {name}_init(&ws);\n\
    for (int i = 0; i < {n}; i++) {{ if (scanf(\"%lf\", &v) != 1) return 0; x[i] = ({name}_real)v; }}\n\
    for (int i = 0; i < {m}; i++) {{ if (scanf(\"%lf\", &v) != 1) return 1; ws.u_prev[i] = ({name}_real)v; }}\n\
    for (int i = 0; i < {w}; i++) {{ if (scanf(\"%lf\", &v) != 1) return 1; r[i] = ({name}_real)v; }}\n\
    (void){upper}_NX;\n    {name}_step(&ws, x, r, u);\n    printf(\"%d\\n\", ws.iterations);\n  }}\n}}\n",
        w = p * (nh + 1),
    );
    let stdout = run_driver(&dir, name, &main, &["-std=c99", "-O2"], points);
    Some(
        stdout
            .lines()
            .map(|l| l.trim().parse().expect("a count"))
            .collect(),
    )
}

#[test]
fn the_emitted_c_replays_the_worst_point_exactly() {
    let c = compile(DI);
    let cert = certify_all(&c, PivotRule::MostViolated);
    let mut points = vec![cert.worst_theta.clone()];
    points.extend(samples(&c, &cert.param_box, 2000, 11));
    let Some(its) = c_iterations(&c, &points) else {
        return;
    };
    assert_eq!(its.len(), points.len());
    assert_eq!(its[0], cert.max_iterations);
    assert!(its.iter().all(|i| *i <= cert.max_iterations));
}

/// A variant of an example: `preview: false` added to its trajectory.
fn without_preview(text: &str) -> String {
    text.replace("trajectory:\n", "trajectory:\n  preview: false\n")
}

fn example(name: &str) -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../examples")
            .join(name),
    )
    .expect("example")
}

/// The examples the issue names, with a time limit: the exploration stops cleanly at
/// the limit (never hangs), the count it reports is attained where it says, and when
/// it completes no random point of Θ nor closed-loop step in Θ (run cold) needs more.
#[test]
fn the_examples_certify_or_stop_cleanly_at_the_limit() {
    for (file, text) in [
        ("dc_servo.yaml", example("dc_servo.yaml")),
        ("afti16.yaml", example("afti16.yaml")),
        (
            "quadcopter.yaml",
            without_preview(&example("quadcopter.yaml")),
        ),
    ] {
        let c = compile(&text);
        let baked = bake(&c.qp, &c.problem).expect("bakes");
        let opts = Options {
            max_seconds: 15.0,
            ..Options::default()
        };
        let cert = certify::certify(&c, &opts).expect("certifies");
        eprintln!(
            "{file}: {} iterations, {} updates, {} regions (+{} open), {} LPs ({} by Clarabel), {:.1} s, complete {}",
            cert.max_iterations,
            cert.max_updates,
            cert.regions,
            cert.open,
            cert.lps,
            cert.lp_fallbacks,
            cert.seconds,
            cert.complete
        );
        assert_eq!(cert.complete, cert.open == 0, "{file}");
        assert!(cert.seconds < 20.0, "{file}: the limit holds");
        assert!(cert.max_iterations >= 2, "{file}");
        assert!(
            certify::replay(&baked, &cert.worst_theta).1 as usize >= cert.max_iterations,
            "{file}: the lower bound is attained"
        );
        if !cert.complete {
            continue;
        }
        assert_eq!(
            certify::replay(&baked, &cert.worst_theta).1 as usize,
            cert.max_iterations,
            "{file}"
        );
        let bx = &cert.param_box;
        for th in samples(&c, bx, 2000, 3) {
            assert!(
                certify::replay(&baked, &th).1 as usize <= cert.max_iterations,
                "{file}"
            );
        }
        // The closed loop, each step's θ solved cold.
        let mut engine = BakedEngine::new(&baked);
        let trace = simulate(&c.problem, c.problem.simulation.steps, &mut engine);
        let mut inside = 0;
        let mut u_prev = c.problem.simulation.u_prev.clone();
        for (k, row) in trace.rows.iter().enumerate() {
            let w = c.problem.reference_window(k as u64);
            let th = c.qp.theta(&row.x, &u_prev, &w);
            u_prev = row.u.clone();
            let in_box =
                (0..th.len()).all(|i| !bx.relevant[i] || (bx.lo[i] <= th[i] && th[i] <= bx.hi[i]));
            if in_box {
                inside += 1;
                let it = certify::replay(&baked, th.as_slice()).1 as usize;
                assert!(it <= cert.max_iterations, "{file} step {k}: {it}");
            }
        }
        assert!(inside > 0, "{file}: the closed loop stays in Θ somewhere");
    }
}

/// The issue's 100 000 random points of Θ, measured once (`--ignored`): none needs
/// more than the certificate.
#[test]
#[ignore]
fn a_hundred_thousand_points_never_exceed_the_certificate() {
    let c = compile(DI);
    let baked = bake(&c.qp, &c.problem).expect("bakes");
    let cert = certify::certify(&c, &Options::default()).expect("certifies");
    let mut worst = 0;
    for th in samples(&c, &cert.param_box, 100_000, 99) {
        let it = certify::replay(&baked, &th).1 as usize;
        assert!(it <= cert.max_iterations, "{th:?}: {it}");
        worst = worst.max(it);
    }
    eprintln!(
        "100000 points: worst {worst}, certified {}",
        cert.max_iterations
    );
}

/// `codegen.iteration_bound: certified` on the double integrator.
fn di_certified() -> String {
    format!("{DI}codegen:\n  iteration_bound: certified\n")
}

/// The steps of a warm-started closed sequence: (status, iterations, u) per θ.
fn warm_steps(baked: &mpc_codegen::bake::Baked, points: &[Vec<f64>]) -> Vec<(i32, u32, Vec<f64>)> {
    use mpc_codegen::sim::StepEngine;
    use nalgebra::DVector;
    let mut e = BakedEngine::new(baked);
    points
        .iter()
        .map(|th| {
            let (x, up, r) = (&th[..2], &th[2..3], &th[3..]);
            let (u, s, i) = e.step(
                &DVector::from_column_slice(x),
                &DVector::from_column_slice(up),
                &DVector::from_column_slice(r),
            );
            (s, i, u.iter().copied().collect())
        })
        .collect()
}

#[test]
fn iteration_bound_certified_bakes_the_cold_count_and_restarts_a_capped_warm_solve_cold() {
    let plain_c = compile(DI);
    let plain = bake(&plain_c.qp, &plain_c.problem).expect("bakes");
    // Without the key nothing is baked (the dims every controller had before).
    assert_eq!(plain.warm_cap(), 0);
    let c = compile(&di_certified());
    let mut baked = bake(&c.qp, &c.problem).expect("bakes");
    let cert = certify::certify(&plain_c, &Options::default()).expect("certifies");
    assert!(cert.complete);
    assert_eq!(baked.warm_cap(), cert.max_iterations);
    assert_eq!(cert.per_step_iterations, 2 * cert.max_iterations);
    // Force the warm solve to its cap: a warm cap of 1 at the worst point (after a step
    // elsewhere, so that the warm start is a real one). The step must restart cold and
    // return the cold answer, bit for bit, after 1 + (cold count) iterations.
    baked.set_warm_cap(1);
    let mut far = cert.worst_theta.clone();
    far[0] = -far[0];
    far[1] = -far[1];
    let seq = vec![far, cert.worst_theta.clone()];
    let got = warm_steps(&baked, &seq);
    let mut cold = BakedEngine::new(&plain);
    cold.set_cold(true);
    let want = {
        use mpc_codegen::sim::StepEngine;
        use nalgebra::DVector;
        let th = &cert.worst_theta;
        cold.step(
            &DVector::from_column_slice(&th[..2]),
            &DVector::from_column_slice(&th[2..3]),
            &DVector::from_column_slice(&th[3..]),
        )
    };
    let (st, it, u) = &got[1];
    assert_eq!(*st, 0, "the restarted step is solved, not capped");
    assert_eq!(want.1, 0);
    assert_eq!(*it as usize, 1 + want.2 as usize);
    assert_eq!(want.2 as usize, cert.max_iterations);
    assert_eq!(u[0].to_bits(), want.0[0].to_bits());
    // The same steps through the emitted C (its WARM_CAP set to 1 likewise).
    let Some(c_out) = c_warm_steps(&c, &seq, 1) else {
        return;
    };
    for (k, ((s, i, u), (cs, ci, cu))) in got.iter().zip(&c_out).enumerate() {
        assert_eq!((s, i), (cs, ci), "step {k}");
        assert_eq!(u[0].to_bits(), cu.to_bits(), "step {k}");
    }
}

#[test]
fn a_bad_iteration_bound_is_a_located_error() {
    let text = format!("{DI}codegen:\n  iteration_bound: sometimes\n");
    let e = pipeline::compile_bytes(text.as_bytes()).expect_err("bad value");
    let msg = e.to_string();
    assert!(
        msg.contains("codegen.iteration_bound")
            && msg.contains("line 13")
            && msg.contains("certified"),
        "{msg}"
    );
    // A spec whose box is unbounded cannot be certified at generation: rejected, named.
    let open = "\
name: open
A: [[1.0, 1.0], [0.0, 1.0]]
B: [[0.5], [1.0]]
C: [[1.0, 0.0]]
Q: 1.0
R: 0.1
N: 4
constraints:
  u: {min: [-1.0], max: [1.0]}
codegen:
  iteration_bound: certified
";
    let e = pipeline::compile_bytes(open.as_bytes()).expect_err("no box");
    let msg = e.to_string();
    assert!(
        msg.contains("codegen.iteration_bound") && msg.contains("certify.x"),
        "{msg}"
    );
}

/// The emitted C of `c` with `<NAME>_WARM_CAP` replaced by `cap`, one workspace stepped
/// warm through `points`: (status, iterations, u[0]) per step.
fn c_warm_steps(c: &Compiled, points: &[Vec<f64>], cap: usize) -> Option<Vec<(i32, u32, f64)>> {
    if !optional_tool(
        have_tool("cc"),
        "cc",
        "the C steps of iteration_bound: certified",
    ) {
        return None;
    }
    let pb = &c.problem;
    let (name, n, m, p, nh) = (&pb.name, pb.nx(), pb.nu(), pb.ny(), pb.horizon);
    let upper = name.to_uppercase();
    let dir = std::env::temp_dir().join(format!("mpc-certify-warm-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let files = emit::generate(
        c,
        Langs {
            rust: false,
            c: true,
        },
    )
    .expect("emits");
    let mut seen = false;
    for f in &files {
        let mut text = f.contents.clone();
        let key = format!("#define {upper}_WARM_CAP ");
        if let Some(at) = text.find(&key) {
            let end = at + text[at..].find('\n').unwrap();
            text.replace_range(at..end, &format!("{key}{cap}"));
            seen = true;
        }
        std::fs::write(dir.join(&f.name), text).unwrap();
    }
    assert!(seen, "the emitted C bakes {upper}_WARM_CAP");
    let main = format!(
        "#include <stdio.h>\n#include \"{name}.h\"\n\
int main(void) {{\n  double v;\n  {name}_workspace ws;\n  {name}_init(&ws);\n  for (;;) {{\n    {name}_real x[{n}], r[{w}], u[{m}];\n\
    int st;\n\
    for (int i = 0; i < {n}; i++) {{ if (scanf(\"%lf\", &v) != 1) return 0; x[i] = ({name}_real)v; }}\n\
    for (int i = 0; i < {m}; i++) {{ if (scanf(\"%lf\", &v) != 1) return 1; ws.u_prev[i] = ({name}_real)v; }}\n\
    for (int i = 0; i < {w}; i++) {{ if (scanf(\"%lf\", &v) != 1) return 1; r[i] = ({name}_real)v; }}\n\
    st = {name}_step(&ws, x, r, u);\n    printf(\"%d %d %.17g\\n\", st, ws.iterations, (double)u[0]);\n  }}\n}}\n",
        w = p * (nh + 1),
    );
    let stdout = run_driver(
        &dir,
        name,
        &main,
        &["-std=c99", "-O2", "-ffp-contract=off"],
        points,
    );
    Some(
        stdout
            .lines()
            .map(|l| {
                let f: Vec<&str> = l.split_whitespace().collect();
                (
                    f[0].parse().unwrap(),
                    f[1].parse().unwrap(),
                    f[2].parse().unwrap(),
                )
            })
            .collect(),
    )
}
