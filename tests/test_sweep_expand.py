"""Sweep expansion against Hydra's own sweeper, seeds, names and what is refused."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser

from aoctl.plan import PlanError, conf_dir
from aoctl.sweep import expand, point_seed
from aoctl.sweep.definition import axis_labels, point_name
from aoctl.sweep.state import SweepError, point_dir


def hydra_jobs(overrides: list[str]) -> list[list[str]]:
    """What Hydra's basic sweeper (``-m``) would launch for these overrides."""
    parsed = OverridesParser.create().parse_overrides(overrides)
    (batch,) = BasicSweeper.split_arguments(parsed, None)
    return batch


@pytest.mark.parametrize("overrides", [
    ["a=1,2,3"],
    ["a=1,2", "b=x,y", "c=5"],
    ["c=5", "a=range(1,4)", "+b.c=choice(0.1,0.2)"],
    ["a=range(0,10,3)", "b=choice('x,y',z)", "d=[1,2]"],
    ["a=0.30,0.4", "b=true,false", "c=null"],
    ["datasets.0.controllers.integrator.gain=0.2,0.3", "atmosphere=kaon303,bench_single_layer"],
])
def test_expansion_matches_hydra(overrides: list[str]) -> None:
    ours = expand(overrides)
    assert [list(p) for p in ours.points] == hydra_jobs(overrides)
    assert not ours.notes


def test_axes_and_base_overrides() -> None:
    ours = expand(["c=5", "a=1,2", "+b=choice(x,y)"])
    assert ours.base == ("c=5",)
    assert [(a.key, a.values) for a in ours.axes] == [("a", ("1", "2")), ("+b", ("x", "y"))]
    assert ours.assignments(3) == {"a": "2", "+b": "y"}
    assert ours.points[3] == ("c=5", "a=2", "+b=y")


def test_float_range_is_rounded_with_a_note() -> None:
    ours = expand(["a=range(0.1,0.5,0.1)"])
    hydra = [float(job[0].split("=")[1]) for job in hydra_jobs(["a=range(0.1,0.5,0.1)"])]
    assert "a=0.30000000000000004" in [job[0] for job in hydra_jobs(["a=range(0.1,0.5,0.1)"])]
    values = [float(v) for v in ours.axes[0].values]
    assert ours.axes[0].values == ("0.1", "0.2", "0.3", "0.4")
    assert values == pytest.approx(hydra, abs=1e-12)
    (note,) = ours.notes
    assert "12 significant digits" in note and "0.30000000000000004" in note
    # Hydra's float range can include its stop: the same points, and the note says so
    quirk = expand(["a=range(0.1,0.4,0.1)"])
    assert [float(v) for v in quirk.axes[0].values] == pytest.approx(
        [float(j[0].split("=")[1]) for j in hydra_jobs(["a=range(0.1,0.4,0.1)"])], abs=1e-12)
    assert quirk.axes[0].values[-1] == "0.4" and "at or past the stop 0.4" in quirk.notes[0]


def test_glob_picks_config_group_options() -> None:
    options = sorted(p.stem for p in (conf_dir() / "atmosphere").glob("*.yaml"))
    ours = expand(["atmosphere=glob(*)"])
    assert ours.axes[0].values == tuple(options)
    assert expand(["atmosphere=glob(*,exclude=kaon*)"]).axes[0].values == tuple(
        o for o in options if not o.startswith("kaon"))


@pytest.mark.parametrize(("overrides", "message"), [
    (["a=interval(0,1)"], "interval() is a continuous range"),
    (["a=shuffle(1,2)"], "shuffle() would change"),
    (["a=1,1,2"], "gives 1 more than once"),
    (["a=range(3,1)"], "gives no values"),
    (["a=1,2", "a=3"], "already set by"),
    (["a=1=,=2=("], "not key=value"),
    (["datasets=glob(*)"], "not one"),
    (["atmosphere=glob(nothing*)"], "matches no option"),
])
def test_refused_sweeps_name_the_override(overrides: list[str], message: str) -> None:
    with pytest.raises(PlanError) as err:
        expand(overrides)
    assert message in str(err.value)
    assert repr(overrides[-1]) in str(err.value) or repr(overrides[0]) in str(err.value)


def test_too_many_points() -> None:
    with pytest.raises(PlanError, match="more than the 100000 allowed"):
        expand(["a=range(1000)", "b=range(1000)"])


def test_point_seed_depends_on_the_point_not_its_order() -> None:
    a = point_seed(7, ["x=1", "y=2"])
    assert a == point_seed(7, ["y=2", "x=1"])  # order of overrides
    assert a != point_seed(8, ["x=1", "y=2"])  # sweep seed
    assert a != point_seed(7, ["x=1", "y=3"])  # values
    assert 0 <= a < 2**32
    seeds = {point_seed(7, [f"x={i}"]) for i in range(200)}
    assert len(seeds) == 200


def test_axis_labels_are_short_and_unique() -> None:
    ours = expand(["datasets.0.controllers.integrator.gain=1,2",
                   "datasets.0.controllers.integrator-b.gain=3,4", "atmosphere.r0_m=0.1,0.2"])
    assert list(axis_labels(ours.axes).values()) == [
        "integrator.gain", "integrator-b.gain", "r0_m"]


@pytest.mark.parametrize("value", ["../../etc", "/abs/path", "a b;c", "x" * 200, "..", ""])
def test_point_names_cannot_leave_the_points_folder(value: str, tmp_path: Path) -> None:
    name = point_name(3, 10, {"k": value}, {"k": "k"})
    assert name.startswith("003") and "/" not in name and len(name) <= 60
    assert point_dir(tmp_path, name).parent == (tmp_path / "points").resolve()
    for bad in ("..", "../x", "a/b", ""):
        with pytest.raises(SweepError):
            point_dir(tmp_path, bad)
