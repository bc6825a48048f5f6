//! The `study` and `validate` subcommands.

use super::{Shard, StudyOptions, slurm};
use anyhow::bail;
use std::path::PathBuf;
use std::process::ExitCode;

/// `ecap-ecs study FILE ...`.
#[derive(clap::Args, Debug)]
pub struct StudyArgs {
    /// Study file (RON) or the name of a shipped study (plate_dx, segal_dx, fe_can_dx,
    /// fe_can_speed, numerics).
    pub file: String,
    /// Output directory (default: out/<study name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads per run (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Run only every N-th variant from K (0 ≤ K < N) and write their runs, not the study's
    /// tables.
    #[arg(long, value_name = "K/N", conflicts_with_all = ["merge", "slurm"])]
    pub shard: Option<Shard>,
    /// Join the runs of shard directories into study.parquet, .md and .png (no runs).
    #[arg(long, value_name = "DIR", num_args = 1.., conflicts_with = "slurm")]
    pub merge: Vec<PathBuf>,
    /// Write a Slurm job array (one shard per task) and a merge job that depends on it into
    /// OUT/slurm/, instead of running.
    #[arg(long)]
    pub slurm: bool,
    /// With --slurm: the number of array tasks (default: one per variant).
    #[arg(long, requires = "slurm")]
    pub tasks: Option<usize>,
    /// With --slurm: an extra #SBATCH option for both jobs, e.g. --sbatch=--time=02:00:00
    /// (repeatable).
    #[arg(long, requires = "slurm", allow_hyphen_values = true)]
    pub sbatch: Vec<String>,
    /// With --slurm: submit the two jobs (OUT/slurm/submit.sh).
    #[arg(long, requires = "slurm")]
    pub submit: bool,
    /// Override a scene value in every variant (added to the study's `set`; repeatable).
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub set: Vec<String>,
    /// No progress.
    #[arg(long, short)]
    pub quiet: bool,
    /// List the variants and exit.
    #[arg(long)]
    pub list: bool,
}

fn pool(threads: Option<usize>) -> anyhow::Result<()> {
    if let Some(n) = threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()?;
    }
    Ok(())
}

fn interrupt_flag() -> anyhow::Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let f = flag.clone();
    ctrlc::set_handler(move || f.store(true, std::sync::atomic::Ordering::Relaxed))?;
    Ok(flag)
}

/// Runs `ecap-ecs study`.
pub fn study(a: StudyArgs) -> anyhow::Result<ExitCode> {
    let set = a
        .set
        .iter()
        .map(|s| crate::scene::parse_override(s))
        .collect::<Result<Vec<_>, _>>()?;
    let ls = super::load(&a.file, &set)?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&ls.study.name));
    if a.list {
        for v in ls.variants() {
            let o: Vec<String> = v
                .overrides
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect();
            println!(
                "{:>4}  {:<28} --set {}",
                v.index,
                v.label,
                o.join(" --set ")
            );
        }
        return Ok(ExitCode::SUCCESS);
    }
    if !a.merge.is_empty() {
        for p in super::write_outputs(&ls, &a.merge, &out)? {
            println!("{}", p.display());
        }
        return Ok(ExitCode::SUCCESS);
    }
    if a.slurm {
        let n = ls.variants().len();
        let tasks = a.tasks.unwrap_or(n);
        if tasks == 0 {
            bail!("--tasks 0: at least one array task");
        }
        let exe = std::env::current_exe()?;
        let files = slurm::write_scripts(
            &ls,
            &slurm::SlurmOptions {
                out: out.clone(),
                tasks,
                threads: a.threads.unwrap_or(1),
                sbatch: a.sbatch.clone(),
            },
            &exe,
        )?;
        for p in &files {
            println!("{}", p.display());
        }
        let submit = files.last().expect("three scripts");
        if a.submit {
            let st = std::process::Command::new("sh").arg(submit).status()?;
            if !st.success() {
                bail!("{} failed: {st}", submit.display());
            }
        } else {
            eprintln!("submit with: sh {}", submit.display());
        }
        return Ok(ExitCode::SUCCESS);
    }
    pool(a.threads)?;
    let flag = interrupt_flag()?;
    let opts = StudyOptions {
        out: out.clone(),
        shard: a.shard,
        progress: !a.quiet,
        interrupt: Some(flag.clone()),
    };
    let ran = super::run_study(&ls, &opts)?;
    if flag.load(std::sync::atomic::Ordering::Relaxed) {
        eprintln!(
            "interrupted: the finished variants are in {}",
            out.display()
        );
        return Ok(ExitCode::from(130));
    }
    match a.shard {
        Some(s) => eprintln!(
            "shard {}/{}: {ran} variants in {}; join the shards with --merge",
            s.k,
            s.n,
            out.display()
        ),
        None => {
            for p in super::write_outputs(&ls, std::slice::from_ref(&out), &out)? {
                println!("{}", p.display());
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
