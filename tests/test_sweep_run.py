"""Sweeps end to end: local workers, numbers equal single runs, resume, failures, summary."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from aoctl.cli import app
from aoctl.sweep import resolve_run

#: A plan small enough that a point runs in well under a second (16 px WFS, 9x9 DM).
TINY = """\
defaults:
  - system: keck_pywfs
  - atmosphere: bench_single_layer
  - controller_defaults: keck_nominal
  - _self_
name: tiny
seed: 3
target: {name: bench-source, h_mag: 8.0}
record: {command_every: 10, map_every: 100, rerun: true}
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
AXES = ["datasets.0.controllers.integrator.gain=0.3,0.4",
        "datasets.0.controllers.integrator-b.gain=0.1,0.2"]
RATIO_KEYS = ("median_ratio", "std_ratio", "median_ref_nm", "median_seg_nm", "std_seg_nm")


def single_runs(plan: Path, points: list[tuple[list[str], int]], out: Path) -> list[dict]:
    """Each point run on its own with ``run_plan`` and its seed, in one fresh process with
    one BLAS thread as sweep workers have (the simulator's numbers depend on the count)."""
    script = (
        "import json, sys\nfrom pathlib import Path\nfrom aoctl.plan import load_plan\n"
        "from aoctl.runner import run_plan\nplan, out, points = json.loads(sys.argv[1])\n"
        "print(json.dumps([run_plan(load_plan(plan, o).with_seed(s), Path(out), seed=s, "
        "progress=False).summary for o, s in points]))\n"
    )
    env = {**os.environ, **dict.fromkeys(("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"), "1")}
    res = subprocess.run([sys.executable, "-c", script, json.dumps([str(plan), str(out), points])],
                         capture_output=True, text=True, env=env, timeout=300, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def invoke(*args: Any) -> Any:
    return CliRunner().invoke(app, [str(a) for a in args])


def points(sweep_dir: Path) -> list[dict[str, Any]]:
    return [json.loads(p.read_text()) for p in sorted(sweep_dir.glob("points/*/point.json"))]


def run_folders(sweep_dir: Path) -> set[Path]:
    return {p.parent for p in sweep_dir.glob("points/*/*/summary.json")}


@pytest.fixture(scope="module")
def plan(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("plan") / "tiny.yaml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def swept(plan: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Any]:
    """One 4-point sweep on 2 local worker processes; (out, sweep folder, CLI result)."""
    out = tmp_path_factory.mktemp("sweeps")
    result = invoke("sweep", plan, *AXES, "--jobs", 2, "--out", out, "--no-progress")
    assert result.exit_code == 0, result.output
    (sweep_dir,) = out.iterdir()
    return out, sweep_dir, result


def test_local_sweep_equals_single_runs(swept, plan: Path, tmp_path: Path) -> None:
    out, sweep_dir, result = swept
    assert sweep_dir.name.endswith("-sweep-tiny")
    assert result.stdout.strip().splitlines()[-1] == str(sweep_dir)
    records = points(sweep_dir)
    assert [r["status"] for r in records] == ["complete"] * 4
    workers = {p.name.split("_")[0] for p in (sweep_dir / "submitit").glob("*_submitted.pkl")}
    assert len(workers) == 2 and {r["worker_job_id"] for r in records} <= workers
    assert len({r["seed"] for r in records}) == 4
    alone = single_runs(plan, [(r["overrides"], r["seed"]) for r in records], tmp_path)
    for rec, single in zip(records, alone, strict=True):
        swept_summary = json.loads((sweep_dir / rec["run_dir"] / "summary.json").read_text())
        assert swept_summary["seed"] == single["seed"] == rec["seed"]
        (a,), (b,) = swept_summary["datasets"], single["datasets"]
        for key in RATIO_KEYS:
            assert a[key] == b[key], key


def test_sweep_json_records_the_definition(swept, plan: Path) -> None:
    _, sweep_dir, _ = swept
    data = json.loads((sweep_dir / "sweep.json").read_text())
    assert data["plan"]["text"] == TINY and data["plan"]["path"] == str(plan.resolve())
    assert [a["key"] for a in data["axes"]] == [a.split("=")[0] for a in AXES]
    assert data["seed"] == 3 and len(data["definition_hash"]) == 64
    assert data["executor"]["executor"] == "local" and data["executor"]["jobs"] == 2
    assert [p["status"] for p in data["points"]] == ["complete"] * 4
    assert data["points"][3]["overrides"] == [
        "datasets.0.controllers.integrator.gain=0.4",
        "datasets.0.controllers.integrator-b.gain=0.2"]
    assert data["points"][3]["name"] == "003-integrator.gain=0.4_integrator-b.gain=0.2"


def test_summary_files_and_heat_map(swept) -> None:
    _, sweep_dir, result = swept
    for name in ("summary.md", "summary.csv", "summary.json", "sweep_median_ratio.png",
                 "sweep_std_ratio.png"):
        assert (sweep_dir / name).stat().st_size > 0, name
    rows = list(csv.DictReader((sweep_dir / "summary.csv").open()))
    assert len(rows) == 4 and rows[0]["integrator.gain"] == "0.3"
    assert rows[3]["integrator-b.gain"] == "0.2" and rows[3]["dataset"] == "switch"
    summary = json.loads((sweep_dir / "summary.json").read_text())
    for row in summary["rows"]:
        run = json.loads((sweep_dir / row["run_dir"] / "summary.json").read_text())
        assert row["median_ratio"] == run["datasets"][0]["median_ratio"]
    assert "integrator-b.gain" in result.stdout and "median_ratio" in result.stdout


def test_summarise_sorts(swept) -> None:
    _, sweep_dir, _ = swept
    result = invoke("sweep", "--summarise", sweep_dir, "--sort", "median_ratio:desc")
    assert result.exit_code == 0, result.output
    rows = json.loads((sweep_dir / "summary.json").read_text())["rows"]
    ratios = [r["median_ratio"] for r in rows]
    assert ratios == sorted(ratios, reverse=True)
    bad = invoke("sweep", "--summarise", sweep_dir, "--sort", "nope")
    assert bad.exit_code == 2 and "--sort" in bad.stderr


def test_bad_sort_stops_before_running(plan: Path, tmp_path: Path) -> None:
    result = invoke("sweep", plan, *AXES, "--sort", "gain", "--out", tmp_path / "o")
    assert result.exit_code == 2 and "integrator.gain" in result.stderr
    assert not (tmp_path / "o").exists()


def test_compare_resolves_sweep_points(swept) -> None:
    _, sweep_dir, _ = swept
    records = points(sweep_dir)
    assert resolve_run(f"{sweep_dir}:2") == sweep_dir / records[2]["run_dir"]
    assert resolve_run(sweep_dir / "points" / records[1]["name"]) == (
        sweep_dir / records[1]["run_dir"])
    result = invoke("compare", f"{sweep_dir}:0", sweep_dir / "points" / records[1]["name"],
                    "--format", "json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["run_a"].endswith(records[0]["run_dir"])
    assert invoke("compare", f"{sweep_dir}:9", f"{sweep_dir}:0").exit_code == 2
    assert "name one of its points" in invoke("compare", sweep_dir, f"{sweep_dir}:0").stderr


def test_resume_skips_finished_and_reruns_failed(swept, plan: Path) -> None:
    out, sweep_dir, _ = swept
    before = run_folders(sweep_dir)
    stamps = {p: p.stat().st_mtime_ns for p in sweep_dir.glob("points/*/point.json")}
    again = invoke("sweep", plan, *AXES, "--jobs", 2, "--out", out, "--no-progress")
    assert again.exit_code == 0, again.output
    assert "4 already complete, 0 run now" in again.stderr
    assert run_folders(sweep_dir) == before and len(list(out.iterdir())) == 1
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps

    # a point that failed and one left running by a killed session run again, in-process
    failed, interrupted = (sweep_dir / "points" / points(sweep_dir)[i]["name"] for i in (1, 2))
    for folder, status in ((failed, "failed"), (interrupted, "running")):
        rec = json.loads((folder / "point.json").read_text())
        (folder / "point.json").write_text(json.dumps({**rec, "status": status}))
    third = invoke("sweep", plan, *AXES, "--executor", "debug", "--out", out, "--no-progress")
    assert third.exit_code == 0, third.output
    assert "2 already complete, 2 run now" in third.stderr
    new = run_folders(sweep_dir) - before
    assert {p.parent for p in new} == {failed, interrupted}
    for folder in (failed, interrupted):
        rec = json.loads((folder / "point.json").read_text())
        assert rec["status"] == "complete" and rec["attempts"] == 2
        assert rec["history"][-1]["status"] in ("failed", "running")
    sessions = json.loads((sweep_dir / "sweep.json").read_text())["sessions"]
    assert [s["run"] for s in sessions] == [4, 0, 2]


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning",
                            "ignore:No artists with labels:UserWarning")  # the diverging loop
def test_runtime_failure_is_reported_and_others_complete(plan: Path, tmp_path: Path) -> None:
    result = invoke("sweep", plan, "datasets.0.controllers.integrator.gain=0.4,1.9",
                    "+datasets.0.controllers.integrator.leak=1.0", "--executor", "debug",
                    "--out", tmp_path, "--no-progress")
    assert result.exit_code == 1, result.output
    (sweep_dir,) = tmp_path.iterdir()
    ok, bad = points(sweep_dir)
    assert ok["status"] == "complete"
    assert bad["status"] == "failed" and "diverged" in bad["error"]
    assert json.loads((sweep_dir / bad["run_dir"] / "summary.json").read_text())[
        "status"] == "failed"
    assert f"point {bad['name']} failed" in result.stderr and "diverged" in result.stderr
    md = (sweep_dir / "summary.md").read_text()
    assert "Failed or incomplete points" in md and bad["name"] in md
    assert (sweep_dir / "sweep_median_ratio.png").is_file()  # line plot over the one axis


def test_invalid_point_stops_everything(plan: Path, tmp_path: Path) -> None:
    out = tmp_path / "runs"
    result = invoke("sweep", plan, "datasets.0.controllers.integrator.gain=0.3,2.5,-1",
                    "--out", out, "--no-progress")
    assert result.exit_code == 2
    assert "2 of 3 sweep points are invalid" in result.stderr
    assert "point 1 (datasets.0.controllers.integrator.gain=2.5)" in result.stderr
    assert "datasets.0.controllers.integrator.gain" in result.stderr
    assert "Traceback" not in result.output and not out.exists()


@pytest.mark.parametrize(("args", "message"), [
    (["--partition", "p"], "only for --executor slurm"),
    (["--no-wait"], "only for --executor slurm"),
    (["--executor", "slurm"], "not on PATH"),
])
def test_bad_executor_settings_exit_2(plan: Path, tmp_path: Path, args, message,
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    if "slurm" in args and (shutil.which("sbatch") or shutil.which("srun")):
        monkeypatch.setenv("PATH", str(tmp_path))
    result = invoke("sweep", plan, "seed=1,2", "--out", tmp_path / "o", *args, "--no-progress")
    assert result.exit_code == 2 and message in result.stderr
    assert not (tmp_path / "o").exists()


def test_seeds_derive_from_the_sweep_seed_unless_swept(plan: Path) -> None:
    from aoctl.sweep import define_sweep, point_seed

    swept = define_sweep(plan, ["seed=5,6", "datasets.0.controllers.integrator.gain=0.3"],
                         check_system=False)
    assert [p.seed for p in swept.points] == [5, 6]  # a swept seed is used as given
    assert [lp.plan.seed for lp in swept.loaded] == [5, 6]
    derived = define_sweep(plan, AXES, seed=11, check_system=False)
    assert [p.seed for p in derived.points] == [point_seed(11, p.overrides)
                                                for p in derived.points]
    flipped = define_sweep(plan, AXES[::-1], seed=11, check_system=False)
    by_overrides = {frozenset(p.overrides): p.seed for p in derived.points}
    assert all(by_overrides[frozenset(p.overrides)] == p.seed for p in flipped.points)
    assert flipped.definition_hash != derived.definition_hash  # other order, other sweep
    assert define_sweep(plan, AXES, seed=11, check_system=False).definition_hash == (
        derived.definition_hash)
