"""SLURM job arrays without a cluster: fake ``sbatch`` / ``srun`` / ``sacct`` on PATH.

The fake ``sbatch`` keeps a copy of the script submitit generates, answers like SLURM
(or fails like it), and writes each array task's stderr where the script says SLURM
would; the fake ``sacct`` reports the state the test chooses.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import sys
import uuid
from pathlib import Path
from typing import Any

import pytest
import submitit.core.core
from typer.testing import CliRunner

from aoctl.cli import app

TINY = """\
defaults:
  - system: keck_pywfs
  - atmosphere: bench_single_layer
  - controller_defaults: keck_nominal
  - _self_
name: tiny
seed: 3
target: {name: bench-source, h_mag: 8.0}
system:
  wfs: {pixels_across: 16}
  dm: {actuators_across: 9}
controller_defaults:
  integrator: {modes: 40}
datasets:
  - name: switch
    duration_frames: 600
    controllers:
      integrator: {gain: 0.4}
      integrator-b: {kind: integrator, gain: 0.2, modes: 40}
    schedule:
      - {at: 0.0, controller: integrator, label: a}
      - {at: 0.5, controller: integrator-b, drop_frames: 20, label: b}
"""
GAINS = "datasets.0.controllers.integrator.gain=0.2,0.3,0.4,0.5"
SLURM_ARGS = ["--executor", "slurm", "--partition", "debugq", "--jobs", "2", "--timeout-min",
              "30", "--mem-gb", "4", "--cpus", "2", "--no-progress"]

SBATCH = """#!/bin/sh
n=$(($(cat "$FAKE_SLURM/calls" 2>/dev/null || echo 0) + 1)); echo $n > "$FAKE_SLURM/calls"
cp "$1" "$FAKE_SLURM/job-$n.sh"
if [ -n "$FAKE_SBATCH_ERROR" ]; then echo "$FAKE_SBATCH_ERROR" >&2; exit 1; fi
err=$(sed -n 's/^#SBATCH --error=//p' "$1")
tasks=$(sed -n 's/^#SBATCH --array=0-\\([0-9]*\\)%.*/\\1/p' "$1")
for i in $(seq 0 "${tasks:-0}"); do
  f=$(echo "$err" | sed "s/%A/$FAKE_JOB/; s/%a/$i/; s/%t/0/; s/%j/$FAKE_JOB/")
  echo "slurmstepd: error: Detected 1 oom_kill event in StepId=$FAKE_JOB.batch" > "$f"
done
echo "Submitted batch job $FAKE_JOB"
"""
SACCT = """#!/bin/sh
echo "JobID|State|NodeList"
for i in 0 1 2 3; do echo "${FAKE_JOB}_$i|${FAKE_SACCT_STATE:-PENDING}|node1"; done
"""


@pytest.fixture
def cluster(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fake SLURM on PATH; returns its state folder (scripts, call count)."""
    state, bin_dir = tmp_path / "slurm", tmp_path / "bin"
    state.mkdir()
    bin_dir.mkdir()
    for name, text in (("sbatch", SBATCH), ("sacct", SACCT), ("srun", "#!/bin/sh\nexit 1\n")):
        (bin_dir / name).write_text(text)
        (bin_dir / name).chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("FAKE_SLURM", str(state))
    # a fresh job id per test: submitit's sacct watcher caches finished jobs by id
    monkeypatch.setenv("FAKE_JOB", str(10_000 + uuid.uuid4().int % 80_000))
    monkeypatch.delenv("FAKE_SBATCH_ERROR", raising=False)
    return state


@pytest.fixture
def plan(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY)
    return path


def invoke(*args: Any) -> Any:
    return CliRunner().invoke(app, [str(a) for a in args])


def points(out: Path) -> list[dict[str, Any]]:
    (sweep_dir,) = out.iterdir()
    return [json.loads(p.read_text()) for p in sorted(sweep_dir.glob("points/*/point.json"))]


def calls(state: Path) -> int:
    return int((state / "calls").read_text()) if (state / "calls").exists() else 0


@pytest.mark.parametrize(("per_job", "array"), [(1, "0-3%2"), (3, "0-1%2")])
def test_job_array_script(cluster: Path, plan: Path, tmp_path: Path, per_job: int,
                          array: str) -> None:
    out = tmp_path / "out"
    result = invoke("sweep", plan, GAINS, *SLURM_ARGS, "--points-per-job", per_job,
                    "--no-wait", "--out", out)
    assert result.exit_code == 0, result.output
    assert "sweep submitted: 4 points" in result.stderr
    script = (cluster / "job-1.sh").read_text()
    flags = dict(re.findall(r"^#SBATCH --([\w-]+)=(.*)$", script, re.M))
    assert flags["array"] == array
    assert flags["partition"] == "debugq"
    assert flags["time"] == str(30 * per_job)  # the limit is per point
    assert flags["mem"] == "4GB" and flags["cpus-per-task"] == "2"
    assert flags["job-name"] == "aoctl-sweep-tiny"
    assert "export OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1}" in script
    command = script.strip().splitlines()[-1]
    assert command.startswith("srun ") and f"{sys.executable} -u -m submitit.core._submit" in (
        command)
    job = os.environ["FAKE_JOB"]
    records = points(out)
    assert all(r["status"] == "pending" for r in records)
    (sweep_dir,) = out.iterdir()
    data = json.loads((sweep_dir / "sweep.json").read_text())
    tasks = [p["job_id"] for p in data["points"]]
    assert tasks == [f"{job}_{i // per_job}" for i in range(4)]
    assert {j["executor"] for j in data["jobs"].values()} == {"slurm"}
    # what array task 0 will run: its points, with their validated plans and seeds
    pickled = pickle.loads((sweep_dir / "submitit" / f"{job}_0_submitted.pkl").read_bytes())
    (work,) = pickled.args
    assert [t.name for t in work.tasks] == [r["name"] for r in records[:per_job]]
    assert [t.seed for t in work.tasks] == [r["seed"] for r in records[:per_job]]
    assert work.tasks[0].loaded.plan.datasets[0].controllers["integrator"].gain == 0.2
    executor = data["executor"]
    assert executor == {**executor, "executor": "slurm", "partition": "debugq", "jobs": 2,
                        "timeout_min": 30, "mem_gb": 4.0, "cpus": 2, "points_per_job": per_job}


def test_resume_waits_for_live_jobs_and_resubmits_dead_ones(cluster: Path, plan: Path,
                                                            tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch):
    out = tmp_path / "out"
    args = ["sweep", plan, GAINS, *SLURM_ARGS, "--no-wait", "--out", out]
    assert invoke(*args).exit_code == 0 and calls(cluster) == 1
    monkeypatch.setenv("FAKE_SACCT_STATE", "RUNNING")
    again = invoke(*args)
    assert again.exit_code == 0, again.output
    assert calls(cluster) == 1  # nothing submitted twice
    assert "4 still queued or running on SLURM" in again.stderr
    monkeypatch.setenv("FAKE_SACCT_STATE", "CANCELLED")
    third = invoke(*args)
    assert third.exit_code == 0, third.output
    assert calls(cluster) == 2
    assert all(r["status"] == "pending" and r["history"] for r in points(out))


def test_sbatch_error_is_reported(cluster: Path, plan: Path, tmp_path: Path,
                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FAKE_SBATCH_ERROR", "sbatch: error: invalid partition specified: debugq")
    out = tmp_path / "out"
    result = invoke("sweep", plan, GAINS, *SLURM_ARGS, "--out", out)
    assert result.exit_code == 1
    records = points(out)
    assert all(r["status"] == "failed" for r in records)
    assert all("invalid partition specified: debugq" in r["error"] for r in records)
    assert "invalid partition specified" in result.stderr


def test_failed_array_task_reports_its_stderr(cluster: Path, plan: Path, tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(submitit.core.core.Job, "_results_timeout_s", 0)
    monkeypatch.setenv("FAKE_SACCT_STATE", "OUT_OF_MEMORY")
    out = tmp_path / "out"
    result = invoke("sweep", plan, GAINS, *SLURM_ARGS, "--out", out)
    assert result.exit_code == 1, result.output
    job = os.environ["FAKE_JOB"]
    for i, rec in enumerate(points(out)):
        assert rec["status"] == "failed"
        assert f"job {job}_{i} failed" in rec["error"]
        assert "oom_kill event" in rec["error"] and "OUT_OF_MEMORY" in rec["error"]
    summary = json.loads(next(out.iterdir()).joinpath("summary.json").read_text())
    assert summary["counts"] == {"failed": 4}
