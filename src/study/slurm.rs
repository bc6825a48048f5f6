//! A study on a Slurm cluster: a job array (`sbatch --array`), task K running
//! `ecap-ecs study FILE --shard K/N --out DIR/shard-K`, and a merge job that starts when
//! every task has finished (`--dependency=afterok`) and writes `DIR/study.*` with
//! `--merge DIR/shard-0 ... DIR/shard-(N-1)`.

use super::LoadedStudy;
use anyhow::Context;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What the scripts run and ask for.
#[derive(Clone, Debug)]
pub struct SlurmOptions {
    /// The study's output directory (absolute in the scripts).
    pub out: PathBuf,
    /// Array tasks (shards); at most the number of variants.
    pub tasks: usize,
    /// Threads (CPUs) per task.
    pub threads: usize,
    /// Extra `#SBATCH` lines for both jobs, e.g. `--partition=short`, `--time=02:00:00`.
    pub sbatch: Vec<String>,
}

fn quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-+=:,@".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

fn absolute(p: &Path) -> anyhow::Result<PathBuf> {
    Ok(if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()?.join(p)
    })
}

/// Writes `DIR/slurm/array.sbatch`, `merge.sbatch` and `submit.sh`; returns their paths
/// (submit.sh last). `exe` is the ecap-ecs binary the jobs run.
pub fn write_scripts(
    ls: &LoadedStudy,
    opts: &SlurmOptions,
    exe: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let n_var = ls.variants().len();
    let n = opts.tasks.clamp(1, n_var.max(1));
    let out = absolute(&opts.out)?;
    let dir = out.join("slurm");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    // A study file is named by its absolute path (the jobs may start elsewhere); a shipped
    // study by its name.
    let file = if Path::new(&ls.file).is_file() {
        absolute(Path::new(&ls.file))?.display().to_string()
    } else {
        ls.file.clone()
    };
    let exe = quote(&exe.display().to_string());
    let name = &ls.study.name;
    let extra: String = opts
        .sbatch
        .iter()
        .map(|l| format!("#SBATCH {l}\n"))
        .collect();
    let outq = quote(&out.display().to_string());
    let mut array = String::new();
    let _ = write!(
        array,
        "#!/bin/bash\n\
         # Study {name}: {n_var} variants in {n} array tasks; task K runs every {n}-th variant from K.\n\
         #SBATCH --job-name={name}\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --ntasks=1\n\
         #SBATCH --cpus-per-task={t}\n\
         #SBATCH --output={o}/slurm/task-%a.log\n\
         {extra}\
         set -euo pipefail\n\
         K=${{SLURM_ARRAY_TASK_ID}}\n\
         exec {exe} study {f} --shard \"$K/{n}\" --out {outq}/shard-\"$K\" --threads {t}\n",
        last = n - 1,
        t = opts.threads,
        o = out.display(),
        f = quote(&file),
    );
    let shards: Vec<String> = (0..n).map(|k| format!("{outq}/shard-{k}")).collect();
    let mut merge = String::new();
    let _ = write!(
        merge,
        "#!/bin/bash\n\
         # Study {name}: joins the {n} shards into {o}/study.parquet, .md and .png.\n\
         #SBATCH --job-name={name}-merge\n\
         #SBATCH --ntasks=1\n\
         #SBATCH --cpus-per-task=1\n\
         #SBATCH --output={o}/slurm/merge.log\n\
         {extra}\
         set -euo pipefail\n\
         exec {exe} study {f} --merge {s} --out {outq}\n",
        o = out.display(),
        f = quote(&file),
        s = shards.join(" "),
    );
    let submit = format!(
        "#!/bin/sh\n\
         # Submits the array and the merge job that waits for it; prints both job ids.\n\
         set -eu\n\
         cd {d}\n\
         array=$(sbatch --parsable array.sbatch)\n\
         array=${{array%%;*}}\n\
         merge=$(sbatch --parsable --dependency=afterok:\"$array\" merge.sbatch)\n\
         echo \"array job $array, merge job ${{merge%%;*}}\"\n",
        d = quote(&dir.display().to_string()),
    );
    let files = [
        (dir.join("array.sbatch"), array),
        (dir.join("merge.sbatch"), merge),
        (dir.join("submit.sh"), submit),
    ];
    for (p, text) in &files {
        std::fs::write(p, text).with_context(|| format!("cannot write {}", p.display()))?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o755))
                .with_context(|| format!("cannot make {} executable", p.display()))?;
        }
    }
    Ok(files.into_iter().map(|f| f.0).collect())
}
