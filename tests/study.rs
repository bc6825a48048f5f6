//! Studies (`ecap-ecs study`): a reduced plate study end to end, shards joined into the rows of
//! one run, the shipped studies, bad study files, and (ignored) a study on a real Slurm.

use ecap_ecs::export::{ColumnData, read_table};
use ecap_ecs::study::{self, Shard, StudyOptions};
use std::path::{Path, PathBuf};

fn load(text: &str) -> study::LoadedStudy {
    study::load_str(text, "test.ron", None, &[]).unwrap()
}

fn opts(out: &Path, shard: Option<Shard>) -> StudyOptions {
    StudyOptions {
        out: out.to_path_buf(),
        shard,
        progress: false,
        interrupt: None,
    }
}

/// The columns that come from the wall clock: the speed, and the Pareto fronts drawn on it.
fn wall_clock(column: &str) -> bool {
    ["wall_seconds", "particle_steps_per_second"].contains(&column) || column.ends_with("_pareto")
}

fn f64s(t: &ecap_ecs::export::Table, c: &str) -> Vec<f64> {
    t.f64(c).unwrap_or_else(|| panic!("no column {c}")).to_vec()
}

/// The plate at H/dx = 5 and 10 to the first return through the rest position (0.18 s; the
/// period is twice that crossing's time): the whole study, its three files, and the period's
/// error falling with dx (H/dx = 10: +7.6 %, as `plate_period_at_h_dx_10`; under a minute in
/// release mode).
#[test]
fn plate_study_error_falls_with_dx() {
    let ls = load(
        r#"Study(
            name: "plate_small",
            scene: "verification/oscillating_plate.ron",
            set: { "run.end_time": "0.18" },
            vary: Zip([Axis(path: "numerics.dx", values: [0.004, 0.002], label: "H/dx", shown: [5, 10])]),
            spacing: "numerics.dx",
            quantities: [
                Quantity(name: "period", path: "measured.tip_period_s", unit: "s",
                         reference: Exact(value: 0.2541, source: "thin plate")),
            ],
        )"#,
    );
    let dir = tempfile::tempdir().unwrap();
    assert_eq!(study::run_study(&ls, &opts(dir.path(), None)).unwrap(), 2);
    let files = study::write_outputs(&ls, &[dir.path().to_path_buf()], dir.path()).unwrap();
    for f in &files {
        assert!(std::fs::metadata(f).unwrap().len() > 100, "{}", f.display());
    }
    let t = read_table(&dir.path().join("study.parquet")).unwrap();
    assert_eq!(t.rows(), 2);
    assert_eq!(f64s(&t, "H/dx"), [5.0, 10.0]);
    let e = f64s(&t, "period_error");
    assert!(e[0] > e[1] && e[1] > 0.0, "period errors {e:?}");
    let order = f64s(&t, "period_order");
    assert!(order[0].is_nan() && order[1] > 0.5, "orders {order:?}");
    let wall = f64s(&t, "wall_seconds");
    assert!(wall.iter().all(|w| *w > 0.0));
    let md = std::fs::read_to_string(dir.path().join("study.md")).unwrap();
    assert!(md.contains("| H/dx |") && md.contains("thin plate"), "{md}");
}

/// Shards K/N run every N-th variant from K; `--merge` of the shards gives the rows of one run,
/// identical in every column but the wall-clock ones (the speed and the Pareto fronts, which
/// are drawn on it; a run gives the same bits anywhere). A
/// grid of two by two short plate runs.
#[test]
fn merged_shards_equal_one_run() {
    let ls = load(
        r#"Study(
            name: "plate_grid",
            scene: "verification/oscillating_plate.ron",
            set: { "run.end_time": "0.01" },
            vary: Grid([
                Axis(path: "numerics.dx", values: [0.005, 0.004]),
                Axis(path: "numerics.cfl", values: [0.2, 0.3]),
            ]),
            spacing: "numerics.dx",
            quantities: [
                Quantity(name: "strain", path: "bodies.plate.max_eq_strain"),
                Quantity(name: "n_steps", path: "steps", reference: Richardson(order: 1.0)),
            ],
        )"#,
    );
    assert_eq!(ls.variants().len(), 4);
    let one = tempfile::tempdir().unwrap();
    study::run_study(&ls, &opts(one.path(), None)).unwrap();
    let shards = tempfile::tempdir().unwrap();
    let dirs: Vec<PathBuf> = (0..3)
        .map(|k| shards.path().join(format!("s{k}")))
        .collect();
    let mut ran = 0;
    for (k, d) in dirs.iter().enumerate() {
        ran += study::run_study(&ls, &opts(d, Some(Shard { k, n: 3 }))).unwrap();
    }
    assert_eq!(ran, 4);
    // A shard alone is not the study.
    let err = study::write_outputs(&ls, &dirs[..1], shards.path()).unwrap_err();
    assert!(
        format!("{err:#}").contains("no finished run of variant"),
        "{err:#}"
    );
    let merged = shards.path().join("merged");
    study::write_outputs(&ls, &dirs, &merged).unwrap();
    study::write_outputs(&ls, &[one.path().to_path_buf()], one.path()).unwrap();
    let a = read_table(&one.path().join("study.parquet")).unwrap();
    let b = read_table(&merged.join("study.parquet")).unwrap();
    assert_eq!(a.columns.len(), b.columns.len());
    for (ca, cb) in a.columns.iter().zip(&b.columns) {
        assert_eq!(ca.name, cb.name);
        if wall_clock(&ca.name) {
            continue;
        }
        match (&ca.data, &cb.data) {
            // NaN (no value) compares by its bits.
            (ColumnData::F64(x), ColumnData::F64(y)) => {
                let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(x), bits(y), "{}", ca.name);
            }
            (x, y) => assert_eq!(x, y, "{}", ca.name),
        }
    }
    // Runs of a different study are refused.
    let other = load(
        r#"Study(name: "x", scene: "verification/oscillating_plate.ron",
             set: { "run.end_time": "0.02" },
             vary: Zip([Axis(path: "numerics.dx", values: [0.005, 0.004])]),
             quantities: [Quantity(name: "s", path: "steps")])"#,
    );
    let err = study::write_outputs(&other, &[one.path().to_path_buf()], shards.path()).unwrap_err();
    assert!(format!("{err:#}").contains("fingerprint"), "{err:#}");
}

/// Every shipped study loads (each variant's scene validates), and every file under
/// scenes/studies/ is shipped as it is.
#[test]
fn shipped_studies_load_and_match_files() {
    let dir = ecap_ecs::scene::scenes_dir().join("studies");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "ron") {
            n += 1;
            let name = p.file_name().unwrap().to_str().unwrap();
            let (_, text) =
                study::find_shipped(name).unwrap_or_else(|| panic!("{name} not shipped"));
            assert_eq!(std::fs::read_to_string(&p).unwrap(), text, "{name}");
        }
    }
    assert_eq!(n, study::STUDIES.len());
    let counts: Vec<(String, usize)> = study::STUDIES
        .iter()
        .map(|(f, _)| {
            let ls = study::load(f, &[]).unwrap();
            (ls.study.name.clone(), ls.variants().len())
        })
        .collect();
    let c = |n: &str| counts.iter().find(|c| c.0 == n).unwrap().1;
    assert_eq!(c("plate_dx"), 4);
    assert_eq!(c("segal_dx"), 4);
    assert_eq!(c("numerics"), 12);
    // One at a time: the base first, then each axis alone; α and β together.
    let ls = study::load("numerics", &[]).unwrap();
    let v = ls.variants();
    assert_eq!(v[0].label, "base");
    let alpha = v.iter().find(|v| v.label == "α=β=0.5").unwrap();
    assert!(
        alpha
            .overrides
            .contains(&("numerics.beta".into(), "0.5".into()))
    );
    assert_eq!(
        alpha.values[0],
        study::Val::Num(0.25),
        "CFL at the scene's value"
    );
}

/// A bad study is refused naming the file, the field, the value and what is allowed.
#[test]
fn bad_studies_are_refused() {
    let bad = |text: &str, want: &str| {
        let e = study::load_str(text, "bad.ron", None, &[]).unwrap_err();
        let m = format!("{e:#}");
        assert!(m.contains("bad.ron") && m.contains(want), "{m}");
    };
    let q = r#"quantities: [Quantity(name: "p", path: "steps")]"#;
    bad(
        &format!(
            r#"Study(name: "a", scene: "nope.ron", vary: Zip([Axis(path: "numerics.dx", values: [1.0])]), {q})"#
        ),
        "no shipped scene",
    );
    bad(
        &format!(
            r#"Study(name: "a", scene: "fe_can.ron", vary: Zip([Axis(path: "numerics.dxx", values: [0.001])]), {q})"#
        ),
        "no field `dxx`",
    );
    bad(
        &format!(
            r#"Study(name: "a", scene: "fe_can.ron", vary: Zip([Axis(path: "numerics.dx", values: [0.001, 0.0005]), Axis(path: "numerics.cfl", values: [0.3])]), {q})"#
        ),
        "Zip axes all of one length",
    );
    bad(
        r#"Study(name: "a", scene: "fe_can.ron", vary: Zip([Axis(path: "numerics.dx", values: [0.001])]),
            quantities: [Quantity(name: "p", path: "steps", reference: Richardson())])"#,
        "need `spacing`",
    );
    bad(
        &format!(
            r#"Study(name: "a", scene: "fe_can.ron", vary: Zip([Axis(path: "numerics.dx", values: [0.001])]), spacing: "numerics.cfl", {q})"#
        ),
        "one of the axes' paths",
    );
    bad(
        &format!(
            r#"Study(name: "a", scene: "fe_can.ron", vary: Zip([Axis(path: "numerics.dx", values: [-0.001])]), {q})"#
        ),
        "dx",
    );
    bad(
        r#"Study(name: "a", scene: "fe_can.ron", vary: Zip([Axis(path: "numerics.dx", values: [0.001])]),
            quantities: [Quantity(name: "steps", path: "steps")])"#,
        "not a table column already",
    );
    assert!(" 3/2".trim().parse::<Shard>().is_err());
    assert_eq!("1/3".parse::<Shard>().unwrap(), Shard { k: 1, n: 3 });
}

/// A coarse study on a real one-node Slurm (`sbatch` on PATH, a running `slurmctld` and
/// `slurmd`; see the README): the job array and the merge job write the same rows as the
/// run on this machine. `.ci/run` runs it when `sbatch` exists.
#[test]
#[ignore = "needs a running Slurm (sbatch, slurmctld, slurmd)"]
fn slurm_study_equals_local_run() {
    let text = r#"Study(
        name: "slurm_check",
        scene: "verification/oscillating_plate.ron",
        set: { "run.end_time": "0.01" },
        vary: Zip([Axis(path: "numerics.dx", values: [0.005, 0.004, 0.0035])]),
        spacing: "numerics.dx",
        quantities: [Quantity(name: "strain", path: "bodies.plate.max_eq_strain"),
                     Quantity(name: "n_steps", path: "steps", reference: Finest)],
    )"#;
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_ecap-ecs"));
    // The jobs run as the submitting user, on this node; a directory they can all reach.
    let base = std::env::temp_dir().join(format!("ecap-ecs-slurm-{}", std::process::id()));
    std::fs::create_dir_all(&base).unwrap();
    let file = base.join("slurm_check.ron");
    std::fs::write(&file, text).unwrap();
    let ls = study::load(file.to_str().unwrap(), &[]).unwrap();
    let local = base.join("local");
    study::run_study(&ls, &opts(&local, None)).unwrap();
    study::write_outputs(&ls, std::slice::from_ref(&local), &local).unwrap();
    let cluster = base.join("cluster");
    let st = std::process::Command::new(&exe)
        .args([
            "study",
            file.to_str().unwrap(),
            "--slurm",
            "--submit",
            "--tasks",
            "2",
        ])
        .arg("--threads")
        .arg("1")
        .arg("--out")
        .arg(&cluster)
        .status()
        .unwrap();
    assert!(st.success());
    let want = cluster.join("study.parquet");
    let start = std::time::Instant::now();
    while !want.is_file() {
        assert!(
            start.elapsed().as_secs() < 600,
            "no {} after 10 minutes; see {}/slurm/*.log and squeue",
            want.display(),
            cluster.display()
        );
        std::thread::sleep(std::time::Duration::from_secs(2));
    }
    // The merge job writes the parquet first: wait for the picture, the last file.
    while !cluster.join("study.png").is_file() {
        std::thread::sleep(std::time::Duration::from_millis(500));
    }
    let a = read_table(&local.join("study.parquet")).unwrap();
    let b = read_table(&want).unwrap();
    for (ca, cb) in a.columns.iter().zip(&b.columns) {
        if !wall_clock(&ca.name) {
            match (&ca.data, &cb.data) {
                (ColumnData::F64(x), ColumnData::F64(y)) => {
                    let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(x), bits(y), "{}", ca.name);
                }
                (x, y) => assert_eq!(x, y, "{}", ca.name),
            }
        }
    }
    let _ = std::fs::remove_dir_all(&base);
}
