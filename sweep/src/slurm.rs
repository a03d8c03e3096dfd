//! The scheduler contract, for Slurm: a job array whose task `i` runs
//! `icrl-sweep run FILE --index i` (`$SLURM_ARRAY_TASK_ID`), at most `K` at a
//! time, and a report job that runs after the array (`--dependency=afterany`).
//! Any launcher that hands out an index (a Kubernetes Indexed Job's
//! `$JOB_COMPLETION_INDEX`, a shell loop) uses the same command.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::error::{Error, Result};
use crate::plan::Plan;

/// What the sbatch scripts ask of the cluster.
#[derive(Debug, Clone, PartialEq)]
pub struct SlurmOptions {
    /// `--partition`; default: the cluster's default partition.
    pub partition: Option<String>,
    /// `--time` per point (`HH:MM:SS`, or any form sbatch takes).
    pub time: String,
    /// `--cpus-per-task`: also the point's training threads.
    pub cpus: usize,
    /// `--mem` per point, if given (`4G`).
    pub mem: Option<String>,
    /// At most this many points at once (`%K` of `--array`); default: all.
    pub max_parallel: Option<usize>,
    /// The `icrl-sweep` binary the jobs run (an absolute path on the cluster's shared file system).
    pub exe: PathBuf,
}

fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

fn absolute(p: &Path) -> Result<PathBuf> {
    std::path::absolute(p).map_err(|e| Error::io(p, e))
}

fn header(plan: &Plan, opts: &SlurmOptions, job: &str, out: &str) -> Result<String> {
    let root = absolute(&plan.root)?;
    let mut s = String::from("#!/bin/bash\n");
    s += &format!(
        "# Written by `icrl-sweep slurm` for the sweep {} ({} points).\n",
        plan.sweep.name,
        plan.points.len()
    );
    s += &format!("#SBATCH --job-name={job}\n");
    if let Some(p) = &opts.partition {
        s += &format!("#SBATCH --partition={p}\n");
    }
    s += &format!(
        "#SBATCH --output={}\n",
        root.join(&plan.sweep.runs_dir).join(&plan.sweep.name).join(out).display()
    );
    s += &format!("#SBATCH --chdir={}\n", root.display());
    Ok(s)
}

/// The job array: one task per point.
pub fn array_script(plan: &Plan, opts: &SlurmOptions) -> Result<String> {
    if opts.cpus == 0 || opts.max_parallel == Some(0) {
        return Err(Error::Sweep {
            file: plan.file.display().to_string(),
            reason: "--cpus and --max-parallel must be at least 1".into(),
        });
    }
    let last = plan.points.len() - 1;
    let limit = opts.max_parallel.map_or(String::new(), |k| format!("%{k}"));
    let mut s = header(plan, opts, &format!("icrl-{}", plan.sweep.name), "slurm-%A_%a.out")?;
    s += &format!("#SBATCH --array=0-{last}{limit}\n");
    s += "#SBATCH --ntasks=1\n";
    s += &format!("#SBATCH --cpus-per-task={}\n", opts.cpus);
    s += &format!("#SBATCH --time={}\n", opts.time);
    if let Some(m) = &opts.mem {
        s += &format!("#SBATCH --mem={m}\n");
    }
    s += "set -euo pipefail\n";
    s += &format!(
        "exec {} run {} --root {} --index \"$SLURM_ARRAY_TASK_ID\" --threads \"${{SLURM_CPUS_PER_TASK:-{}}}\"\n",
        quote(&absolute(&opts.exe)?.display().to_string()),
        quote(&absolute(&plan.file)?.display().to_string()),
        quote(&absolute(&plan.root)?.display().to_string()),
        opts.cpus
    );
    Ok(s)
}

/// The report job, run once the array `after` has ended (whatever its tasks' exit codes).
pub fn report_script(plan: &Plan, opts: &SlurmOptions, after: Option<&str>) -> Result<String> {
    let mut s =
        header(plan, opts, &format!("icrl-{}-report", plan.sweep.name), "slurm-report-%j.out")?;
    if let Some(id) = after {
        if id.is_empty() || !id.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':') {
            return Err(Error::Scheduler(format!("--after {id:?} is not a job id")));
        }
        s += &format!("#SBATCH --dependency=afterany:{id}\n");
    }
    s += "#SBATCH --ntasks=1\n#SBATCH --cpus-per-task=1\n#SBATCH --time=00:30:00\n";
    s += "set -euo pipefail\n";
    s += &format!(
        "exec {} report {} --root {}\n",
        quote(&absolute(&opts.exe)?.display().to_string()),
        quote(&absolute(&plan.file)?.display().to_string()),
        quote(&absolute(&plan.root)?.display().to_string())
    );
    Ok(s)
}

/// Writes a script (executable, atomically) and returns its path.
pub fn write_script(path: &Path, text: &str) -> Result<PathBuf> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    icrl_env::shared::io::write_atomic(path, text.as_bytes())?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))
            .map_err(|e| Error::io(path, e))?;
    }
    Ok(path.to_path_buf())
}

/// Submits a script with `sbatch --parsable` (plus `extra` arguments) and returns the job id.
pub fn submit(script: &Path, extra: &[&str]) -> Result<String> {
    let out =
        Command::new("sbatch").arg("--parsable").args(extra).arg(script).output().map_err(|e| {
            Error::Scheduler(format!("cannot run sbatch: {e} (is Slurm installed here?)"))
        })?;
    if !out.status.success() {
        return Err(Error::Scheduler(format!(
            "sbatch {} failed: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let id = text.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() {
        return Err(Error::Scheduler(format!("sbatch {} printed no job id", script.display())));
    }
    Ok(id)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::SweepFile;

    #[test]
    fn the_array_script_runs_one_point_per_task_and_the_report_after() {
        let sweep = SweepFile::parse("name = \"s\"\n[grid]\nseed = [0, 1, 2]\n", "s.toml").unwrap();
        let plan =
            Plan::expand(sweep, Path::new("/work/sweeps/s.toml"), Path::new("/work")).unwrap();
        let opts = SlurmOptions {
            partition: Some("cpu".into()),
            time: "01:00:00".into(),
            cpus: 4,
            mem: Some("8G".into()),
            max_parallel: Some(2),
            exe: "/opt/bin/icrl-sweep".into(),
        };
        let s = array_script(&plan, &opts).unwrap();
        for line in [
            "#SBATCH --array=0-2%2",
            "#SBATCH --cpus-per-task=4",
            "#SBATCH --time=01:00:00",
            "#SBATCH --partition=cpu",
            "#SBATCH --mem=8G",
            "#SBATCH --chdir=/work",
            "#SBATCH --output=/work/runs/sweeps/s/slurm-%A_%a.out",
            "exec '/opt/bin/icrl-sweep' run '/work/sweeps/s.toml' --root '/work' --index \"$SLURM_ARRAY_TASK_ID\" --threads \"${SLURM_CPUS_PER_TASK:-4}\"",
        ] {
            assert!(s.lines().any(|l| l == line), "missing {line:?} in\n{s}");
        }
        assert!(s.starts_with("#!/bin/bash\n"));
        let r = report_script(&plan, &opts, Some("1234")).unwrap();
        assert!(r.lines().any(|l| l == "#SBATCH --dependency=afterany:1234"), "{r}");
        assert!(
            r.lines()
                .any(|l| l
                    == "exec '/opt/bin/icrl-sweep' report '/work/sweeps/s.toml' --root '/work'"),
            "{r}"
        );
        assert!(report_script(&plan, &opts, Some("1; rm -rf /")).is_err());
        let all = array_script(
            &plan,
            &SlurmOptions { max_parallel: None, partition: None, mem: None, ..opts.clone() },
        )
        .unwrap();
        assert!(
            all.lines().any(|l| l == "#SBATCH --array=0-2")
                && !all.contains("--partition")
                && !all.contains("--mem"),
            "{all}"
        );
        assert!(array_script(&plan, &SlurmOptions { cpus: 0, ..opts }).is_err());
        assert_eq!(quote("it's"), "'it'\\''s'");
    }
}
