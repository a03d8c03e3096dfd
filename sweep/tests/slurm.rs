//! The Slurm path against a real Slurm (tools/slurm-local.sh starts a
//! single-node cluster): a micro sweep submitted as a job array with
//! `sbatch --wait`, then the report as a job that depends on the array.
//! Skipped with a notice where `sbatch` does not work, except under CI (`CI`
//! set: .ci/run starts the cluster, so a missing one is a broken install) or
//! with `ICRL_REQUIRE_SLURM=1`, where that is a failure.

mod common;

use std::process::Command;

use common::{cli, text, write_sweep};
use icrl_sweep::summary::{self, Status};
use icrl_sweep::Plan;

fn slurm_works() -> Result<(), String> {
    let out = Command::new("sinfo")
        .args(["-h", "-o", "%T"])
        .output()
        .map_err(|e| format!("sinfo: {e}"))?;
    let states = String::from_utf8_lossy(&out.stdout);
    if !out.status.success()
        || !states.lines().any(|l| ["idle", "mixed", "allocated"].contains(&l.trim()))
    {
        return Err(format!(
            "no Slurm node is up (sinfo: {} {})",
            states.trim(),
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Ok(())
}

#[test]
fn a_micro_sweep_runs_as_a_slurm_array_and_reports_as_a_dependent_job() {
    if let Err(why) = slurm_works() {
        assert!(
            std::env::var("ICRL_REQUIRE_SLURM").map_or(true, |v| v != "1"),
            "ICRL_REQUIRE_SLURM=1 but {why}"
        );
        icrl_test_support::test_input::missing(
            "the Slurm test",
            &format!("{why} (start a cluster with: bash tools/slurm-local.sh)"),
        );
        return;
    }
    let root = tempfile::tempdir().unwrap();
    let file = write_sweep(root.path(), "slurm-micro", "[grid]\nseed = [0, 1]\n");
    let f = file.to_str().unwrap();
    let o =
        cli(root.path(), &["slurm", f, "--cpus", "1", "--time", "00:20:00", "--max-parallel", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    let script = String::from_utf8_lossy(&o.stdout).trim().to_string();
    assert!(std::fs::read_to_string(&script).unwrap().contains("#SBATCH --array=0-1%2"));

    let sub = Command::new("sbatch").args(["--parsable", "--wait", &script]).output().unwrap();
    assert!(sub.status.success(), "sbatch --wait failed: {}", text(&sub));
    let job = String::from_utf8_lossy(&sub.stdout).trim().split(';').next().unwrap().to_string();
    let plan = Plan::load(&file, root.path()).unwrap();
    for p in &plan.points {
        let s = summary::read(&plan, p).unwrap().unwrap_or_else(|| {
            panic!(
                "no summary for {} after the array; logs in {}",
                p.id,
                plan.run_dir(p).parent().unwrap().display()
            )
        });
        assert_eq!(s.status, Status::Done, "{:?}", s.error);
        assert_eq!(s.threads, 1, "the point trained with its --cpus-per-task");
    }

    let o = cli(root.path(), &["slurm", f, "--after", &job]);
    assert!(o.status.success(), "{}", text(&o));
    let report = String::from_utf8_lossy(&o.stdout).trim().to_string();
    assert!(std::fs::read_to_string(&report)
        .unwrap()
        .contains(&format!("--dependency=afterany:{job}")));
    let sub = Command::new("sbatch").args(["--wait", &report]).output().unwrap();
    assert!(sub.status.success(), "the report job failed: {}", text(&sub));
    let csv = std::fs::read_to_string(plan.results_dir().join("summary.csv")).unwrap();
    assert_eq!(
        csv.lines().filter(|l| l.contains(",done,")).count(),
        4,
        "two points x two splits:\n{csv}"
    );
}
