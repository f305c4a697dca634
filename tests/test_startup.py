"""Start-up: what the CLI imports, and the composed plan through the calibration cache.

No timings here (they are in benchmarks/startup.py): these tests guard what makes a warm
start short (heavy packages not imported before they are needed, Hydra skipped on a warm
plan cache) and that the plan cache gives the plan exactly as composing it does.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from aoctl import cache
from aoctl.plan import compose_cache, load_plan

ROOT = Path(__file__).resolve().parents[1]
PLAN = ROOT / "experiments" / "bench-integrator.yaml"
#: Packages the commands import only where they are used (after the loop, or not at all
#: for this plan): the viewer, figures, ADI / FITS, the statistics of the summary.
HEAVY = ("rerun", "matplotlib", "vip_hci", "astropy", "pandas", "hydra", "omegaconf")


def _modules_after(code: str, env: dict[str, str] | None = None) -> set[str]:
    """Top-level packages (and scipy sub-packages) in sys.modules after ``code`` runs."""
    probe = (f"{code}\nimport sys, json\n"
             "print(json.dumps(sorted({m if m.startswith('scipy.') else m.split('.')[0] "
             "for m in sys.modules if m.count('.') <= 1})))")
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True, cwd=ROOT, env={**os.environ, **(env or {})})
    return set(json.loads(res.stdout.splitlines()[-1]))


def test_importing_the_cli_and_the_runner_loads_no_heavy_package():
    mods = _modules_after("import aoctl.cli, aoctl.runner")
    assert not mods & set(HEAVY), sorted(mods & set(HEAVY))


def test_importing_the_cli_loads_no_scipy_statistics():
    mods = _modules_after("import aoctl.cli")
    assert "scipy.stats" not in mods and "scipy.signal" not in mods


def test_the_runner_and_the_loop_load_no_scipy_signal_or_statistics():
    """The loop's lfilter is loaded without scipy.signal (``aoctl.sim.lfilter``), the
    science package without ``ratios`` (scipy.stats, the intervals after the run)."""
    mods = _modules_after("import aoctl.runner, aoctl.sim.loop, aoctl.sim.vibration, "
                          "aoctl.telemetry.replay\nfrom aoctl.science import ScienceSession")
    assert not mods & {"scipy.signal", "scipy.stats"}, sorted(mods & {"scipy.signal",
                                                                     "scipy.stats"})


#: Run the main plan and print the packages loaded when the first frame starts, then stop.
FIRST_FRAME_PROBE = """
import json, os, sys
import aoctl.timings as timings
mark = timings.SetupClock.first_frame
def probe(self):
    mark(self)
    print(json.dumps(sorted({m if m.startswith("scipy.") else m.split(".")[0]
                             for m in sys.modules if m.count(".") <= 1})), flush=True)
    os._exit(0)
timings.SetupClock.first_frame = probe
from aoctl.cli import main
sys.argv = ["aoctl", "run", PLAN, "--length-scale", "0.05", "--no-progress", "--out", OUT]
main()
"""
#: What the first frame does not need: the recording's SDK (its own process writes the
#: .rrd), the figures and statistics of the summary, scipy.signal (aoctl.sim.lfilter),
#: scipy.special and scipy.fft (the covariance's Bessel function and the diffractive
#: pyramid, cold builds only), Hydra on a warm plan cache.
NOT_BEFORE_THE_FIRST_FRAME = {*HEAVY, "pyarrow", "scipy.signal", "scipy.stats",
                              "scipy.special", "scipy.fft"}


def test_nothing_the_first_frame_does_not_need_is_imported_before_it(tmp_path: Path):
    code = f"PLAN, OUT = {str(PLAN)!r}, {str(tmp_path / 'runs')!r}\n{FIRST_FRAME_PROBE}"
    for _ in range(2):  # the first fills the session's cache if it is cold; then warm
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             cwd=ROOT, timeout=600)
        assert res.returncode == 0, res.stderr[-3000:]
    mods = set(json.loads(res.stdout.splitlines()[-1]))
    assert "aoctl" in mods and "h5py" in mods  # it did get to the first frame
    assert not mods & NOT_BEFORE_THE_FIRST_FRAME, sorted(mods & NOT_BEFORE_THE_FIRST_FRAME)


def test_a_warm_plan_cache_loads_the_plan_without_hydra(tmp_path: Path):
    env = {cache.ENV_DIR: str(tmp_path / "cache"), cache.ENV_OFF: ""}
    load = f"from aoctl.plan import load_plan\nload_plan({str(PLAN)!r})"
    cold = _modules_after(load, env)
    warm = _modules_after(load, env)
    assert "hydra" in cold  # composed by Hydra the first time ...
    assert not warm & {"hydra", "omegaconf"}  # ... read from the cache the second



@pytest.mark.parametrize("overrides", [(), ("atmosphere.r0_m=0.12", "seed=3")])
def test_the_plan_is_the_same_off_cold_and_warm(cold: Path, monkeypatch: pytest.MonkeyPatch,
                                                overrides: tuple[str, ...]):
    fresh = load_plan(PLAN, overrides)  # cold: composed by Hydra, stored
    warm = load_plan(PLAN, overrides)  # read from the entries
    monkeypatch.setenv(cache.ENV_OFF, "1")
    off = load_plan(PLAN, overrides)
    assert len(list((cold / "plan").glob("*.npz"))) >= 2  # composed and resolved
    for other in (warm, off):
        assert json.dumps(other.resolved) == json.dumps(fresh.resolved)  # key order too
        assert other.plan == fresh.plan


def test_the_key_follows_every_config_file_and_the_overrides(cold: Path, tmp_path: Path):
    conf = tmp_path / "conf"
    (conf / "system").mkdir(parents=True)
    (conf / "system" / "a.yaml").write_text("x: 1\n")
    calls: list[int] = []

    def compose() -> dict:
        calls.append(1)
        return {"x": len(calls), "f": 0.1, "flag": True, "none": None, "list": [1, 2.5]}

    first = compose_cache.composed(conf, "text", (), compose)
    assert compose_cache.composed(conf, "text", (), compose) == first
    assert len(calls) == 1  # the second call read the entry
    (conf / "system" / "a.yaml").write_text("x: 2\n")  # a config group file changed
    compose_cache.composed(conf, "text", (), compose)
    compose_cache.composed(conf, "text", ("x=3",), compose)  # another override
    compose_cache.composed(conf, "other text", ("x=3",), compose)  # another plan
    (conf / "system" / "b.yaml").write_text("x: 2\n")  # a new option in a group
    compose_cache.composed(conf, "other text", ("x=3",), compose)
    assert len(calls) == 5
    (conf / "system" / "notes.py").write_text("")  # not copied for Hydra: same key
    compose_cache.composed(conf, "other text", ("x=3",), compose)
    assert len(calls) == 5


@pytest.mark.parametrize("value", [{"x": float("nan")}, {1: "int key"}, {"t": (1, 2)}],
                         ids=["nan", "int-key", "tuple"])
def test_what_json_does_not_give_back_exactly_is_never_stored(cold: Path, value: dict):
    calls: list[int] = []

    def resolve() -> dict:
        calls.append(1)
        return value

    for _ in range(2):
        assert compose_cache.resolved({"a": "b"}, resolve) is value
    assert len(calls) == 2
    assert not list((cold / "plan").glob("*.npz"))


def test_an_error_is_raised_every_time_and_never_stored(cold: Path, tmp_path: Path):
    def compose() -> dict:
        raise ValueError("bad plan")

    for _ in range(2):
        with pytest.raises(ValueError, match="bad plan"):
            compose_cache.composed(tmp_path, "text", (), compose)
    assert not list((cold / "plan").glob("*.npz"))
