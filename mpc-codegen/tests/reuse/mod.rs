//! What lets a test do its work once and on every core: [`par_map`] spreads independent
//! jobs (C builds, closed loops) over the machine's cores, and [`golden_xu`] reads the
//! reference engine's closed loop of an example from `tests/golden/` instead of running
//! Clarabel again. Included (`mod reuse;`) by `c_matrix.rs`, `footprint.rs`,
//! `tracking.rs` and `c_valgrind_threads.rs`.
#![allow(dead_code)]

use std::path::Path;

/// `items.iter().map(f).collect()`, with the calls spread over the machine's cores
/// (`std::thread::available_parallelism`, at most one thread per item; `MPC_TEST_THREADS`
/// overrides it). The results keep the order of `items`, so whatever a test prints or
/// asserts from them is the same as with the sequential loop; a panic in `f` is re-raised.
pub fn par_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let workers = std::env::var("MPC_TEST_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, items.len().max(1));
    if workers == 1 {
        return items.iter().map(f).collect();
    }
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= items.len() {
                        break;
                    }
                    let r = f(&items[i]);
                    out.lock().unwrap_or_else(|e| e.into_inner())[i] = Some(r);
                }
            });
        }
    });
    out.into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_iter()
        .map(|r| r.expect("every item was mapped"))
        .collect()
}

/// The reference engine's closed loop of the example named `name` as
/// `tests/golden/<name>.csv` records it, per step (x, u). `golden.rs` holds the reference
/// engine to these files within 1e-7, so a test may compare an engine with them instead
/// of running the (slow) reference engine again. Panics when the file or a column is
/// missing.
pub fn golden_xu(name: &str, nx: usize, nu: usize) -> Vec<(Vec<f64>, Vec<f64>)> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../tests/golden/{name}.csv"));
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (UPDATE_GOLDEN=1 writes it)", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |key: String| {
        header
            .iter()
            .position(|h| *h == key)
            .unwrap_or_else(|| panic!("{}: no column {key}", path.display()))
    };
    let xs: Vec<usize> = (0..nx).map(|i| col(format!("x{i}"))).collect();
    let us: Vec<usize> = (0..nu).map(|i| col(format!("u{i}"))).collect();
    lines
        .map(|l| {
            let f: Vec<f64> = l
                .split(',')
                .map(|v| v.parse::<f64>().expect("a number in the golden CSV"))
                .collect();
            (
                xs.iter().map(|&i| f[i]).collect(),
                us.iter().map(|&i| f[i]).collect(),
            )
        })
        .collect()
}

/// The largest relative difference |a - b| / max(1, |b|) of a trace's inputs (and
/// states, with `with_x`) from a golden loop ([`golden_xu`]); infinite when the step
/// counts differ.
pub fn golden_diff(
    trace: &mpc_codegen::trace::Trace,
    golden: &[(Vec<f64>, Vec<f64>)],
    with_x: bool,
) -> f64 {
    if trace.rows.len() != golden.len() {
        return f64::INFINITY;
    }
    let mut worst = 0.0f64;
    for (row, (gx, gu)) in trace.rows.iter().zip(golden) {
        let xs = if with_x { &gx[..] } else { &[][..] };
        let rx = if with_x { row.x.as_slice() } else { &[][..] };
        if rx.len() != xs.len() || row.u.len() != gu.len() {
            return f64::INFINITY;
        }
        for (a, b) in rx.iter().chain(row.u.iter()).zip(xs.iter().chain(gu)) {
            worst = worst.max((a - b).abs() / 1f64.max(b.abs()));
        }
    }
    worst
}
