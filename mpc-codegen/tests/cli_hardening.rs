//! The command line against hostile or careless use (issue 14): bounded flags, a CSV
//! streamed row by row, output replaced as a unit, the overwrite marker on the first
//! line only, the spec never overwritten, devices and pipes refused, short CSV
//! numbers, output folders on a mount point or under a read-only parent, `$CC` with
//! arguments.
//!
//! Some cases need privileges (chattr +i, mount) or Linux's /proc; where the machine
//! lacks them the test says `skipping: ...` on the standard error (shown by `cargo
//! test` for passing tests too) and passes. A missing tool (a C compiler, mkfifo) goes
//! through `optional_tool`, which fails under `CI=true`.

use std::io::{BufRead, BufReader};

use mpc_codegen::engine::compiled::{optional_tool, say_skipping};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const EXE: &str = env!("CARGO_BIN_EXE_mpc-gen");

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(name)
}

fn tmp(label: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("mpc-gen-hard-{label}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).expect("tmp");
    p
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs `cmd`; kills it after `limit` (returns `None` then).
fn run_for(cmd: &mut Command, limit: Duration) -> Option<Output> {
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let start = Instant::now();
    loop {
        if child.try_wait().expect("wait").is_some() {
            return Some(child.wait_with_output().expect("output"));
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

/// `chattr +i` on `path` when the machine allows it; the guard undoes it.
struct Immutable(PathBuf);

impl Immutable {
    fn set(path: &Path) -> Option<Immutable> {
        let ok = Command::new("chattr")
            .arg("+i")
            .arg(path)
            .output()
            .is_ok_and(|o| o.status.success());
        ok.then(|| Immutable(path.to_path_buf()))
    }
}

impl Drop for Immutable {
    fn drop(&mut self) {
        let _ = Command::new("chattr").arg("-i").arg(&self.0).output();
    }
}

/// A tmpfs mounted on a folder; unmounted on drop.
struct Mount(PathBuf);

impl Mount {
    fn tmpfs(at: &Path) -> Option<Mount> {
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=16m", "mpc-gen-test"])
            .arg(at)
            .output()
            .is_ok_and(|o| o.status.success());
        ok.then(|| Mount(at.to_path_buf()))
    }
}

impl Drop for Mount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).output();
    }
}

fn listing(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .expect("dir")
        .map(|e| {
            let e = e.expect("entry");
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap_or_default(),
            )
        })
        .collect();
    v.sort();
    v
}

fn generate(spec: &Path, dir: &Path, extra: &[&str]) -> Output {
    Command::new(EXE)
        .arg(spec)
        .args(extra)
        .arg("-o")
        .arg(dir)
        .output()
        .expect("runs")
}

// ---- item 1: the flags are bounded and the CSV is streamed --------------------------

#[test]
fn steps_and_samples_are_bounded_with_a_message_naming_the_flag() {
    let spec = example("dc_motor.yaml");
    for steps in [
        "18446744073709551615",
        "100000000000",
        "20000000",
        "0",
        "-3",
        "x",
    ] {
        let out = run_for(
            Command::new(EXE)
                .arg("simulate")
                .arg(&spec)
                .arg(format!("--steps={steps}")),
            Duration::from_secs(30),
        )
        .unwrap_or_else(|| panic!("--steps {steps} runs on instead of failing at once"));
        assert_eq!(
            out.status.code(),
            Some(2),
            "--steps {steps}: {}",
            stderr(&out)
        );
        let err = stderr(&out);
        assert!(
            err.contains("--steps") && err.contains("1000000"),
            "--steps {steps}: {err}"
        );
        assert!(out.stdout.is_empty());
    }
    for samples in ["18446744073709551615", "100000000000", "1000001"] {
        let out = run_for(
            Command::new(EXE)
                .arg("verify")
                .arg(&spec)
                .arg(format!("--samples={samples}"))
                .args(["--engines", "rust"]),
            Duration::from_secs(30),
        )
        .unwrap_or_else(|| panic!("--samples {samples} runs on instead of failing at once"));
        assert_eq!(out.status.code(), Some(2), "--samples {samples}");
        let err = stderr(&out);
        assert!(
            err.contains("--samples") && err.contains("1000000"),
            "--samples {samples}: {err}"
        );
    }
}

/// A spec with wide rows (20 states, 20 outputs) and a QP of one variable: each CSV
/// row is about 0.5 kB and each step is cheap.
fn wide_spec(dir: &Path) -> PathBuf {
    let n = 20;
    let eye = |d: f64| {
        let rows: Vec<String> = (0..n)
            .map(|i| {
                let r: Vec<String> = (0..n)
                    .map(|j| if i == j { format!("{d}") } else { "0".into() })
                    .collect();
                format!("[{}]", r.join(", "))
            })
            .collect();
        format!("[{}]", rows.join(", "))
    };
    let b: Vec<String> = (0..n)
        .map(|i| format!("[{}]", 0.1 + 0.01 * i as f64))
        .collect();
    let x0: Vec<String> = (0..n)
        .map(|i| format!("{}", 1.0 + i as f64 / 7.0))
        .collect();
    let text = format!(
        "name: wide\nA: {}\nB: [{}]\nC: {}\nQ: {}\nR: 1.0\nN: 1\nsimulation:\n  x0: [{}]\n",
        eye(0.9),
        b.join(", "),
        eye(1.0),
        eye(1.0),
        x0.join(", ")
    );
    let path = dir.join("wide.yaml");
    std::fs::write(&path, text).expect("spec");
    path
}

fn vm_hwm_kb(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

#[test]
fn the_csv_is_streamed_so_memory_does_not_grow_with_the_steps() {
    if !Path::new("/proc/self/status").exists() {
        say_skipping("the peak memory is read from /proc, which this system lacks");
        return;
    }
    let dir = tmp("stream");
    let spec = wide_spec(&dir);
    let steps = 40_000u64;
    let mut child: Child = Command::new(EXE)
        .arg("simulate")
        .arg(&spec)
        .args(["--steps", &steps.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let pid = child.id();
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    let mut seen = 0u64;
    let mut early = None;
    let mut late = None;
    for line in lines.by_ref() {
        let line = line.expect("line");
        assert!(!line.is_empty());
        seen += 1;
        if seen == 200 {
            early = vm_hwm_kb(pid);
        }
        // With 4000 rows (2 MB) still unread, the process cannot have finished: it
        // waits on the pipe, and its peak so far is that of the whole loop.
        if seen == steps - 4000 {
            late = vm_hwm_kb(pid);
        }
    }
    let status = child.wait().expect("wait");
    assert!(status.success());
    assert_eq!(seen, steps + 1, "header and one row per step");
    let (early, late) = (early.expect("early peak"), late.expect("late peak"));
    println!(
        "peak memory: {early} kB after 200 rows, {late} kB after {} rows",
        steps - 4000
    );
    // Holding the loop would take 36 000 rows x (0.5 kB of text + 0.5 kB of vectors);
    // the version that did peaked at 784 MB for 60 000 steps of this spec.
    assert!(
        late < 40_000,
        "peak {late} kB after {} rows: the loop is held in memory",
        steps - 4000
    );
    assert!(
        late < early + 8_000,
        "memory grew from {early} kB to {late} kB"
    );
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 3: the files are replaced as a unit ---------------------------------------

fn old_files(dir: &Path, name: &str) {
    for ext in ["rs", "h", "c"] {
        let comment = if ext == "rs" { "//" } else { "/*" };
        std::fs::write(
            dir.join(format!("{name}.{ext}")),
            format!("{comment} Generated by mpc-gen 0.0.1 from the spec `{name}`.\nold {ext}\n"),
        )
        .expect("old file");
    }
}

#[test]
fn a_target_that_cannot_be_replaced_leaves_every_old_file_in_place() {
    let dir = tmp("unit");
    let out = dir.join("out");
    std::fs::create_dir_all(&out).expect("out");
    old_files(&out, "speed_tracking");
    let before = listing(&out);
    // The last file renamed is made immutable: the .rs and .h before it would be new.
    let Some(_guard) = Immutable::set(&out.join("speed_tracking.c")) else {
        say_skipping("chattr +i is not available here (needs root and ext2/3/4, xfs, btrfs)");
        return;
    };
    let o = generate(&example("speed_tracking.yaml"), &out, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("restored"), "{}", stderr(&o));
    assert_eq!(listing(&out), before, "every old file, nothing else");
    drop(_guard);
    // Once the file can be replaced, the run goes through and leaves nothing stray.
    let o = generate(&example("speed_tracking.yaml"), &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let after = listing(&out);
    assert_eq!(
        after.len(),
        3,
        "{:?}",
        after.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    assert!(after.iter().all(|(_, body)| !body.starts_with(b"old")));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_killed_run_is_rolled_back_by_the_next_run() {
    // What a run killed after its first rename leaves: the new .rs in place, the old
    // .h and .c, and the staging folder with the journal and the backups.
    let dir = tmp("killed");
    let out = dir.join("out");
    std::fs::create_dir_all(&out).expect("out");
    old_files(&out, "speed_tracking");
    let stage = out.join(".mpc-gen-4294967001.tmp");
    std::fs::create_dir_all(stage.join("new")).expect("stage");
    std::fs::create_dir_all(stage.join("old")).expect("stage");
    for ext in ["rs", "h", "c"] {
        let name = format!("speed_tracking.{ext}");
        std::fs::copy(out.join(&name), stage.join("old").join(&name)).expect("backup");
        std::fs::write(
            stage.join("new").join(&name),
            "// Generated by mpc-gen 9\nnew\n",
        )
        .expect("new");
    }
    std::fs::write(
        stage.join("journal"),
        "old speed_tracking.rs\nold speed_tracking.h\nold speed_tracking.c\n",
    )
    .expect("journal");
    std::fs::rename(
        stage.join("new/speed_tracking.rs"),
        out.join("speed_tracking.rs"),
    )
    .expect("first rename");
    // The next run undoes the killed one, then writes its files as usual.
    std::fs::write(out.join("extra.txt"), "mine").expect("extra");
    let o = generate(&example("speed_tracking.yaml"), &out, &["--lang", "rust,c"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let after = listing(&out);
    assert!(
        !after.iter().any(|(n, _)| n.starts_with(".mpc-gen")),
        "stray: {after:?}"
    );
    assert_eq!(after.len(), 4);
    assert!(
        after
            .iter()
            .all(|(n, b)| n == "extra.txt" || !b.ends_with(b"old rs\n"))
    );
    // A run that fails its own checks (here a foreign .h) still undoes the killed run
    // first: the folder is left as it was before the killed run.
    std::fs::remove_dir_all(&out).expect("reset");
    std::fs::create_dir_all(stage.join("old")).expect("stage");
    old_files(&out, "speed_tracking");
    for ext in ["rs", "h", "c"] {
        let name = format!("speed_tracking.{ext}");
        std::fs::copy(out.join(&name), stage.join("old").join(&name)).expect("backup");
    }
    std::fs::write(
        stage.join("journal"),
        "old speed_tracking.rs\nold speed_tracking.h\nold speed_tracking.c\n",
    )
    .expect("journal");
    std::fs::write(
        out.join("speed_tracking.rs"),
        "// Generated by mpc-gen 9\nnew\n",
    )
    .expect("new");
    std::fs::write(out.join("speed_tracking.h"), "user's own header\n").expect("foreign");
    std::fs::copy(
        out.join("speed_tracking.h"),
        stage.join("old/speed_tracking.h"),
    )
    .expect("b");
    let o = generate(&example("speed_tracking.yaml"), &out, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let after = listing(&out);
    assert!(
        !after.iter().any(|(n, _)| n.starts_with(".mpc-gen")),
        "stray: {after:?}"
    );
    let rs = &after
        .iter()
        .find(|f| f.0 == "speed_tracking.rs")
        .expect("rs")
        .1;
    assert!(
        rs.ends_with(b"old rs\n"),
        "the killed run's .rs is rolled back"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_folder_that_another_run_is_writing_is_left_alone() {
    if !Path::new("/proc/self/comm").exists() {
        say_skipping("whether a run is alive is read from /proc, which this system lacks");
        return;
    }
    let dir = tmp("busy");
    let out = dir.join("out");
    std::fs::create_dir_all(&out).expect("out");
    old_files(&out, "speed_tracking");
    // Another mpc-gen, alive (blocked on a pipe nobody reads), owns a staging folder.
    let mut other = Command::new(EXE)
        .arg("simulate")
        .arg(wide_spec(&dir))
        .args(["--steps", "1000000"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("starts");
    let stage = out.join(format!(".mpc-gen-{}.tmp", other.id()));
    std::fs::create_dir_all(stage.join("old")).expect("stage");
    std::fs::write(stage.join("journal"), "old speed_tracking.rs\n").expect("journal");
    let before = listing(&out);
    let o = generate(&example("speed_tracking.yaml"), &out, &[]);
    let _ = other.kill();
    let _ = other.wait();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("another mpc-gen run"), "{}", stderr(&o));
    assert_eq!(listing(&out), before);
    // Once that process is gone, its folder is an interrupted run's and is undone.
    let o = generate(&example("speed_tracking.yaml"), &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(listing(&out).len(), 3);
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 4: the marker must be the first line --------------------------------------

#[test]
fn the_marker_counts_only_as_the_first_line() {
    let dir = tmp("marker");
    let out = dir.join("out");
    std::fs::create_dir_all(&out).expect("out");
    for text in [
        "// my controller\n// Generated by mpc-gen, then edited by hand\nfn main() {}\n",
        "fn main() {} // not Generated by mpc-gen\n",
        "\n// Generated by mpc-gen 0.1.0\n",
    ] {
        std::fs::write(out.join("speed_tracking.rs"), text).expect("user file");
        let o = generate(&example("speed_tracking.yaml"), &out, &["--lang", "rust"]);
        assert_eq!(o.status.code(), Some(1), "overwrote {text:?}");
        assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
        assert_eq!(
            std::fs::read_to_string(out.join("speed_tracking.rs")).expect("read"),
            text
        );
    }
    // A file generated earlier (marker on the first line) is replaced.
    let o = generate(
        &example("speed_tracking.yaml"),
        &out,
        &["--lang", "rust", "--force"],
    );
    assert!(o.status.success());
    let o = generate(&example("speed_tracking.yaml"), &out, &["--lang", "rust"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 5: simulate -o never overwrites the spec or a foreign file ----------------

fn simulate(spec: &Path, out: &Path, extra: &[&str]) -> Output {
    Command::new(EXE)
        .arg("simulate")
        .arg(spec)
        .args(["--steps", "3"])
        .args(extra)
        .arg("-o")
        .arg(out)
        .output()
        .expect("runs")
}

#[test]
fn simulate_never_overwrites_the_spec_and_protects_other_files() {
    let dir = tmp("sim-out");
    let spec = dir.join("spec.yaml");
    std::fs::copy(example("dc_motor.yaml"), &spec).expect("spec");
    let text = std::fs::read(&spec).expect("read");
    let link = dir.join("linked.csv");
    std::fs::hard_link(&spec, &link).expect("hard link");
    for target in [&spec, &link] {
        for force in [&[][..], &["--force"][..]] {
            let o = simulate(&spec, target, force);
            assert_eq!(o.status.code(), Some(2), "{force:?}: {}", stderr(&o));
            assert!(stderr(&o).contains("spec being read"), "{}", stderr(&o));
            assert!(!stderr(&o).contains("pass --force"), "{}", stderr(&o));
            assert_eq!(std::fs::read(&spec).expect("read"), text);
        }
    }
    // A file that is not a CSV of ours is kept without --force ...
    let notes = dir.join("notes.txt");
    std::fs::write(&notes, "my notes\n").expect("notes");
    let o = simulate(&spec, &notes, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&notes).expect("read"), "my notes\n");
    // ... and replaced with it.
    let o = simulate(&spec, &notes, &["--force"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        std::fs::read_to_string(&notes)
            .expect("read")
            .starts_with("k,t,")
    );
    // A CSV written earlier is replaced without --force, and so is an empty file.
    let o = simulate(&spec, &notes, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let empty = dir.join("empty.csv");
    std::fs::write(&empty, "").expect("empty");
    assert!(simulate(&spec, &empty, &[]).status.success());
    // The CSV lands in place atomically: no temporary file is left.
    let names: Vec<String> = std::fs::read_dir(&dir)
        .expect("dir")
        .map(|e| e.expect("e").file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!names.iter().any(|n| n.contains("mpc-gen")), "{names:?}");
    // -o /dev/null is written directly (it is not replaced by a regular file).
    if Path::new("/dev/null").exists() {
        let o = simulate(&spec, Path::new("/dev/null"), &[]);
        assert!(o.status.success(), "{}", stderr(&o));
        let meta = std::fs::metadata("/dev/null").expect("meta");
        assert!(!meta.is_file());
    }
    // A folder is refused, and --force is not offered for it.
    let o = simulate(&spec, &dir, &["--force"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!stderr(&o).contains("pass --force"), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn generation_never_overwrites_the_spec_and_offers_force_only_where_it_helps() {
    let dir = tmp("gen-spec");
    // A spec whose file name is one of the outputs (here speed_tracking.c).
    let spec = dir.join("speed_tracking.c");
    let mut text = String::from("# Generated by mpc-gen? No: a spec.\n");
    text.push_str(&std::fs::read_to_string(example("speed_tracking.yaml")).expect("read"));
    std::fs::write(&spec, &text).expect("spec");
    let o = generate(&spec, &dir, &["--force"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("spec being read"), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&spec).expect("read"), text);
    // A folder in the way: --force cannot help, so it is not suggested.
    let out = dir.join("out");
    std::fs::create_dir_all(out.join("speed_tracking.rs")).expect("folder in the way");
    let o = generate(&example("speed_tracking.yaml"), &out, &[]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("not a regular file"), "{}", stderr(&o));
    assert!(!stderr(&o).contains("pass --force"), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 11: devices and pipes are refused at once ---------------------------------

#[test]
fn devices_pipes_and_folders_are_refused_at_once() {
    let dir = tmp("special");
    let mut cases: Vec<PathBuf> = vec![dir.clone()];
    if Path::new("/dev/zero").exists() {
        cases.push("/dev/zero".into());
    }
    let fifo = dir.join("spec.fifo");
    if optional_tool(
        Command::new("mkfifo")
            .arg(&fifo)
            .output()
            .is_ok_and(|o| o.status.success()),
        "the FIFO case",
        "mkfifo is not available",
    ) {
        cases.push(fifo);
    }
    for path in &cases {
        for sub in [&["check"][..], &["simulate"][..], &[][..]] {
            let mut cmd = Command::new(EXE);
            cmd.args(sub).arg(path);
            if sub.is_empty() {
                cmd.arg("-o").arg(dir.join("out"));
            }
            let o = run_for(&mut cmd, Duration::from_secs(20))
                .unwrap_or_else(|| panic!("{sub:?} {} does not return", path.display()));
            assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
            assert!(stderr(&o).contains("not a regular file"), "{}", stderr(&o));
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 14: CSV numbers in their shortest form ------------------------------------

#[test]
fn csv_numbers_are_short() {
    let dir = tmp("short");
    let spec = dir.join("tiny.yaml");
    std::fs::write(
        &spec,
        "name: tiny\nA: [[0.5, 0], [0, 0.5]]\nB: [[1], [1]]\nC: [[1, 0]]\nQ: 1\nR: 1\nN: 2\n\
         simulation:\n  x0: [5e-324, -1e25]\n  steps: 3\n",
    )
    .expect("spec");
    let o = Command::new(EXE)
        .arg("simulate")
        .arg(&spec)
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = String::from_utf8(o.stdout).expect("utf-8");
    let row: Vec<&str> = csv.lines().nth(1).expect("row 0").split(',').collect();
    assert_eq!(&row[2..4], &["5e-324", "-1e25"], "{csv}");
    for field in csv.lines().skip(1).flat_map(|l| l.split(',')) {
        assert!(field.len() <= 49, "{field}");
        field.parse::<f64>().expect("a number");
    }
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 15: the staging folder lives inside DIR -----------------------------------

#[test]
fn an_output_folder_under_a_read_only_parent_is_written() {
    let dir = tmp("ro-parent");
    let parent = dir.join("parent");
    let out = parent.join("out");
    std::fs::create_dir_all(&out).expect("out");
    // As root a mode of 0555 does not stop anything: an immutable parent does.
    let _guard = if is_root() {
        match Immutable::set(&parent) {
            Some(g) => g,
            None => {
                say_skipping("running as root, and chattr +i is not available here");
                return;
            }
        }
    } else {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&parent, std::fs::Permissions::from_mode(0o555)).expect("chmod");
        Immutable(PathBuf::from("/nonexistent-mpc-gen-guard"))
    };
    assert!(
        std::fs::create_dir(parent.join("probe")).is_err(),
        "the parent is not read-only"
    );
    for _ in 0..2 {
        let o = generate(&example("dc_motor.yaml"), &out, &[]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(listing(&out).len(), 3);
    drop(_guard);
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(&parent, std::fs::Permissions::from_mode(0o755));
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn an_output_folder_that_is_a_mount_point_is_written() {
    let dir = tmp("mount");
    let out = dir.join("out");
    std::fs::create_dir_all(&out).expect("out");
    let Some(mount) = Mount::tmpfs(&out) else {
        say_skipping("cannot mount a tmpfs here (needs root)");
        return;
    };
    for _ in 0..2 {
        let o = generate(&example("dc_motor.yaml"), &out, &[]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(listing(&out).len(), 3);
    drop(mount);
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 16: $CC with arguments ----------------------------------------------------

#[test]
fn cc_with_arguments_is_split_into_program_and_flags() {
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let program = cc.split_whitespace().next().unwrap_or("cc").to_string();
    if !optional_tool(
        Command::new(&program)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success()),
        "cc_with_arguments_is_split_into_program_and_flags",
        &format!("no C compiler ({program})"),
    ) {
        return;
    }
    let o = Command::new(EXE)
        .arg("simulate")
        .arg(example("dc_motor.yaml"))
        .args(["--engine", "c", "--steps", "3"])
        .env("CC", format!("{program} -O0 -Wall"))
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 4);
}
