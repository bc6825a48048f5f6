//! Checkpoint and resume: a run killed with SIGKILL keeps its frames and its checkpoint
//! readable, and `--resume` continues it to the same bits as the run that was never stopped.

use ecap_ecs::export::read_table;
use ecap_ecs::run::checkpoint::Checkpoint;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The bare billet at dx = 1 mm (coupled damage, debris repulsion, wall guard), a frame and
/// a checkpoint every 10 µs (≈ 140 steps), 1,800 steps.
const ARGS: &[&str] = &[
    "scene",
    "mg_bare.ron",
    "--set",
    "numerics.dx=0.001",
    "--set",
    "output.frame_interval=1e-5",
    "--set",
    "output.maps=[]",
    "--set",
    "output.curves=false",
    "--steps",
    "1800",
    "--threads",
    "1",
    "-q",
];

fn exe() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ecap-ecs"))
}

fn run(extra: &[&str]) {
    let out = exe().args(ARGS).args(extra).output().unwrap();
    assert!(
        out.status.success(),
        "{extra:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn frames(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir.join("frames"))
        .map(|d| d.map(|e| e.unwrap().path()).collect())
        .unwrap_or_default();
    v.retain(|p| p.extension().is_some_and(|e| e == "parquet"));
    v.sort();
    v
}

/// Frames and series byte for byte, the summary without its wall-clock fields.
fn assert_same_outputs(a: &Path, b: &Path) {
    let (fa, fb) = (frames(a), frames(b));
    assert_eq!(fa.len(), fb.len(), "frame counts");
    assert!(fa.len() > 5);
    for (x, y) in fa.iter().zip(&fb) {
        assert_eq!(x.file_name(), y.file_name());
        assert!(
            std::fs::read(x).unwrap() == std::fs::read(y).unwrap(),
            "{} differs from {}",
            y.display(),
            x.display()
        );
    }
    for f in ["series.parquet", "boundaries.parquet", "scene.json"] {
        assert!(
            std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
            "{f} differs"
        );
    }
    let summary = |d: &Path| {
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap())
                .unwrap();
        for k in ["wall_seconds", "particle_steps_per_second"] {
            v.as_object_mut().unwrap().remove(k);
        }
        v
    };
    assert_eq!(summary(a), summary(b));
}

#[test]
fn a_killed_run_resumes_to_the_same_bits() {
    let tmp = tempfile::tempdir().unwrap();
    let plain = tmp.path().join("plain");
    let whole = tmp.path().join("whole");
    let killed = tmp.path().join("killed");
    let p = |d: &Path| d.to_str().unwrap().to_string();

    // Uninterrupted, with and without checkpoints: writing them changes nothing.
    run(&["--out", &p(&plain)]);
    run(&["--out", &p(&whole), "--checkpoint-every", "1e-5"]);
    assert_same_outputs(&plain, &whole);

    // Killed with SIGKILL once it has written a checkpoint and two frames.
    let mut child = exe()
        .args(ARGS)
        .args(["--out", &p(&killed), "--checkpoint-every", "1e-5"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !(killed.join("checkpoint.bin").is_file() && frames(&killed).len() >= 2) {
        assert!(t0.elapsed() < Duration::from_secs(600), "no checkpoint");
        assert!(child.try_wait().unwrap().is_none(), "ended before the kill");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    let status = child.wait().unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(status.signal(), Some(9), "{status:?}");
    }
    assert!(!killed.join("summary.json").exists());

    // What it left is readable: every frame, the series, the checkpoint.
    for f in frames(&killed) {
        read_table(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
    }
    read_table(&killed.join("series.parquet")).unwrap();
    let ck = Checkpoint::read(&killed).unwrap();
    assert!(ck.driver.steps_done > 0 && ck.driver.frames >= 1);

    // Resumed: the same bits as the run never stopped.
    run(&["--resume", &p(&killed)]);
    assert_same_outputs(&whole, &killed);
}

#[test]
fn resume_refuses_another_scene_and_a_missing_checkpoint() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let d = dir.to_str().unwrap();
    let out = exe().args(ARGS).args(["--resume", d]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("checkpoint.bin"), "{err}");

    let out = exe()
        .args([
            "scene",
            "mg_bare.ron",
            "--set",
            "numerics.dx=0.001",
            "--steps",
            "200",
        ])
        .args([
            "--set",
            "output.maps=[]",
            "--set",
            "output.curves=false",
            "-q",
        ])
        .args(["--threads", "1", "--out", d, "--checkpoint-every", "1e-6"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let out = exe()
        .args([
            "scene",
            "mg_bare.ron",
            "--set",
            "numerics.dx=0.001",
            "--steps",
            "400",
        ])
        .args(["--set", "numerics.cfl=0.25"])
        .args(["-q", "--threads", "1", "--resume", d])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("another scene"), "{err}");
}
