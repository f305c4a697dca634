"""Segment statistics and Table 1 ratios on synthetic series with known medians and stds."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from aoctl.metrics.intervals import METHODS
from aoctl.metrics.ratio_table import significance
from aoctl.metrics.stats import ratio_rows, segment_stats
from aoctl.metrics.summary import build_summary, render_markdown, render_table, write_summary
from aoctl.metrics.table1 import table1_settings
from aoctl.record.fake import fake_blocks, fake_segments, write_fake_h5
from aoctl.record.hdf5 import HDF5Recorder

N = 40_000  # frames per dataset: 20000 per segment


def _ratio_tolerance(ref: tuple[float, float], seg: tuple[float, float], n: int) -> tuple:
    """5-sigma sampling tolerance of the median ratio and the std ratio for normal samples."""
    se_median = [math.sqrt(math.pi / 2) * s / math.sqrt(n) for _, s in (ref, seg)]
    se_std = [s / math.sqrt(2 * (n - 1)) for _, s in (ref, seg)]
    r_median, r_std = ref[0] / seg[0], ref[1] / seg[1]
    tol_median = 5 * r_median * math.hypot(se_median[0] / ref[0], se_median[1] / seg[0])
    tol_std = 5 * r_std * math.hypot(se_std[0] / ref[1], se_std[1] / seg[1])
    return r_median, tol_median, r_std, tol_std


def test_segment_stats_ignores_masked_and_nan_values() -> None:
    values = np.array([1.0, 2.0, 3.0, np.nan, 100.0])
    stats = segment_stats(values, [True, True, True, True, False])
    assert stats == {"median": 2.0, "std": 1.0, "mean": 2.0, "frames": 3}
    empty = segment_stats(values, np.zeros(5, bool))
    assert empty["frames"] == 0 and math.isnan(empty["median"])


def test_ratios_match_known_distributions(tmp_path: Path) -> None:
    ref, seg = (100.0, 10.0), (80.0, 5.0)
    segments = fake_segments(N, settings=[{"gain": 0.3, "ho_gain": 0.0, "cof_lod": 3},
                                          {"m": 0.56, "order": 10}])
    path = write_fake_h5(tmp_path / "t.h5", {"0": (segments, [ref, seg])}, seed=11)
    (row,) = ratio_rows(path)
    r_median, tol_median, r_std, tol_std = _ratio_tolerance(ref, seg, N // 2)
    assert row["median_ratio"] == pytest.approx(r_median, abs=tol_median)
    assert row["std_ratio"] == pytest.approx(r_std, abs=tol_std)
    assert row["median_ref_nm"] == pytest.approx(100, abs=5 * 1.2533 * 10 / math.sqrt(N // 2))
    assert row["frames"] == N and row["contrast_ratio_3lod"] is None
    assert (row["reference"], row["segment"]) == ("int0", "eof1")
    # the true pupil RMS is sampled every 50 frames (NaN between): 1.3 x the WFS RMS here
    assert row["true_frames_seg"] == N // 2 // 50
    assert row["true_median_ratio"] == pytest.approx(r_median, rel=0.05)
    assert table1_settings(row["settings"]) == {
        "Integrator gain": 0.3, "Mixing factor (m)": 0.56, "HO gain": 0.0, "CoF": 3, "Order": 10,
    }


def test_dropped_frames_are_excluded(tmp_path: Path) -> None:
    segments = fake_segments(4000, drop_frames=300)
    path = tmp_path / "t.h5"
    with HDF5Recorder(path, {"plan": "p"}) as rec:
        rec.begin_dataset("0", {}, 4000, segments)
        for block in fake_blocks(segments, [(100, 10), (80, 5)]):
            block.series["wfs_rms_nm"][block.dropped] = 1e6  # a switch transient
            rec.write(block)
        rec.end_dataset("complete")
    (row,) = ratio_rows(path)
    assert row["frames_seg"] == 2000 - 300 and row["frames_ref"] == 2000
    assert row["std_seg_nm"] < 10 and row["median_seg_nm"] < 90


@pytest.mark.parametrize("compare_to", [0, "int0"])
def test_compare_to_is_honoured(tmp_path: Path, compare_to: int | str) -> None:
    segments = fake_segments(6000, at=(0, 1 / 3, 2 / 3), controllers=("int", "eof", "eof"))
    segments[2]["compare_to"] = compare_to  # the second predictor against the integrator
    path = write_fake_h5(tmp_path / "t.h5",
                         {"0": (segments, [(100, 10), (80, 5), (50, 5)])})
    rows = ratio_rows(path)
    assert [(r["reference"], r["segment"]) for r in rows] == [("int0", "eof1"), ("int0", "eof2")]
    assert rows[1]["median_ratio"] == pytest.approx(2.0, rel=0.02)


def test_summary_json_keeps_the_contract_keys(tmp_path: Path) -> None:
    segments = fake_segments(2000, at=(0, 0.3, 0.6), controllers=("int", "eof", "int"))
    path = write_fake_h5(tmp_path / "telemetry.h5",
                         {"A": (fake_segments(2000), [(100, 10), (80, 5)]),
                          "B": (segments, [(100, 10), (80, 5), (100, 10)])})
    summary = build_summary("plan-x", "complete", 5, ratio_rows(path))
    json_path, md_path = write_summary(tmp_path, summary)
    loaded = json.loads(json_path.read_text())
    assert set(loaded) == {"plan", "status", "seed", "datasets"}
    assert (loaded["plan"], loaded["status"], loaded["seed"]) == ("plan-x", "complete", 5)
    assert [e["name"] for e in loaded["datasets"]] == ["A", "B", "B"]
    for entry in loaded["datasets"]:
        assert list(entry)[:6] == ["name", "median_ratio", "std_ratio", "contrast_ratio_3lod",
                                   "frames", "settings"]
        assert isinstance(entry["median_ratio"], float) and isinstance(entry["frames"], int)
        assert entry["contrast_ratio_3lod"] is None and isinstance(entry["settings"], dict)
    assert [(e["reference"], e["segment"]) for e in loaded["datasets"][1:]] == [
        ("int0", "eof1"), ("eof1", "int2")]

    md = md_path.read_text()
    assert ("| Dataset | Compared (ref -> seg) | Median ref/seg (Keck, Table 1) "
            "| Std ref/seg (Keck, Table 1) | Contrast 3 l/D ref/seg (Table 1) "
            "| Median ref/seg (every mode) | Median ref/seg (whole pupil) "
            "| Integrator gain ref/seg | Mixing factor (m) ref/seg | HO gain ref/seg "
            "| CoF ref/seg | Order ref/seg |") in md
    assert "| B | eof1 -> int2 |" in md and f"{loaded['datasets'][0]['median_ratio']:.2f}" in md
    text = render_table(summary)
    assert "A" in text and f"{loaded['datasets'][0]['std_ratio']:.2f}" in text


def test_build_summary_validates_status_and_extra() -> None:
    with pytest.raises(ValueError, match="status"):
        build_summary("p", "done", 1, [])
    with pytest.raises(ValueError, match="seed"):
        build_summary("p", "complete", 1, [], {"seed": 2})
    assert build_summary("p", "failed", 1, [], {"duration_s": float("nan")})["duration_s"] is None


#: A resolved plan's atmosphere and system: memories 2 (4) D / v_min = 2000 (4000) frames.
CONFIG = {"atmosphere": {"layers": [{"cn2_fraction": 1.0, "wind_speed_ms": 10.0}]},
          "system": {"diameter_m": 10.0, "frame_rate_hz": 1000.0}}


def _switch_and_solo(tmp_path: Path, config: dict | None = None) -> dict:
    """A g = 0.4 -> 0.3 switch (medians 100 / 80, Keck RMS 0.9 x) and a one-segment dataset."""
    switch = fake_segments(N, settings=[{"kind": "integrator", "gain": 0.4},
                                        {"kind": "integrator", "gain": 0.3}],
                           controllers=("integrator", "integrator-g03"))
    solo = fake_segments(N // 2, at=(0.0,), controllers=("integrator",),
                         settings=[{"kind": "integrator", "gain": 0.4}])
    path = write_fake_h5(tmp_path / "t.h5", {"sw": (switch, [(100, 10), (80, 5)]),
                                             "solo": (solo, [(90, 8)])}, seed=2,
                           run_attrs={"plan": "p", "seed": 2, "config": config or {}})
    return build_summary("p", "complete", 1, ratio_rows(path))


def test_single_segment_dataset_gets_its_statistics_and_no_ratio(tmp_path: Path) -> None:
    summary = _switch_and_solo(tmp_path)
    (solo,) = [e for e in summary["datasets"] if e["name"] == "solo"]
    assert solo["kind"] == "segment" and solo["reference"] is None
    assert solo["median_ratio"] is None and solo["std_ratio"] is None
    n = N // 2  # normal samples: 5-sigma tolerances of the median and the std
    assert solo["median_seg_nm"] == pytest.approx(90, abs=5 * 1.2533 * 8 / math.sqrt(n))
    assert solo["std_seg_nm"] == pytest.approx(8, abs=5 * 8 / math.sqrt(2 * n))
    assert solo["cm_median_seg_nm"] == pytest.approx(0.9 * solo["median_seg_nm"], rel=1e-6)
    assert solo["frames"] == n
    md, text = render_markdown(summary), render_table(summary)
    assert "| solo | integrator0 (alone) |" in md
    assert f"| {solo['median_seg_nm']:.1f} |" in md  # in the per-segment table
    assert "solo" in text and "(alone)" in text and "— / 90.0" in text


@pytest.mark.parametrize(("config", "method", "memory"),
                         [(CONFIG, "kernel", {"median": 2000, "std": 4000}),
                          (None, "variance-time", {"median": None, "std": None})])
def test_keck_style_ratios_have_intervals_that_say_their_method(
        tmp_path: Path, config: dict | None, method: str, memory: dict) -> None:
    """20000-frame segments: longer than 2 / 4 s memories (kernel); no profile: variance-time."""
    summary = _switch_and_solo(tmp_path, config)
    (sw,) = [e for e in summary["datasets"] if e["name"] == "sw"]
    assert sw["ci_memory_frames"] == memory
    assert sw["ci_bandwidth_frames"] == (N // 2 if method == "kernel" else None)
    for prefix in ("", "cm_", "true_"):
        for stat in ("median", "std"):
            key = f"{prefix}{stat}_ratio"
            lo, hi = sw[f"{key}_ci"]
            assert lo < sw[key] < hi, key
            assert sw["ci_method"][f"{key}_ci"] == METHODS[method]
    # the Keck RMS is 0.9 x the WFS RMS in the fake: same ratios, same interval
    assert sw["cm_median_ratio"] == pytest.approx(sw["median_ratio"], rel=1e-6)
    assert sw["cm_median_ratio_ci"] == pytest.approx(sw["median_ratio_ci"], rel=1e-5)
    r_median, tol, r_std, tol_std = _ratio_tolerance((100, 10), (80, 5), N // 2)
    lo, hi = sw["cm_median_ratio_ci"]
    # tol is 5 iid sigmas. Kernel: no wider than ~8 of them (t3, a good se estimate).
    # Variance-time, no finite memory: 2 x 4.79 (its critical value as T / memory -> 0)
    # x se with se from ~4 independent differences, at most sqrt(chi2_4(0.999) / 4) =
    # 2.15 iid sigmas: no wider than 21 sigmas.
    assert lo < r_median < hi and hi - lo < (8 if method == "kernel" else 21) * tol / 5
    lo, hi = sw["cm_std_ratio_ci"]
    assert lo < r_std < hi


def test_labels_name_the_segments_and_both_controllers_settings(tmp_path: Path) -> None:
    summary = _switch_and_solo(tmp_path)
    md, text = render_markdown(summary), render_table(summary)
    head = md.splitlines()[[i for i, line in enumerate(md.splitlines())
                            if line.startswith("| Dataset")][0]]
    assert "Median ref/seg (Keck, Table 1)" in head and "Median ref/seg (every mode)" in head
    assert "Median ref/seg (whole pupil)" in head and "Integrator gain ref/seg" in head
    assert head.index("Keck, Table 1") < head.index("every mode") < head.index("whole pupil")
    assert "| sw | integrator0 -> integrator-g031 |" in md
    assert "0.400 / 0.300" in md  # both controllers' gains
    assert "Median_int/Median_pred" not in md
    assert "(Keck, Table 1)" in text and "integrator0 ->" in text
    (sw,) = [e for e in summary["datasets"] if e["name"] == "sw"]
    sentence = significance(sw)
    assert sentence.startswith("sw (integrator0 -> integrator-g031): median ratio (Keck-style)")
    assert "excludes 1: integrator-g031 has the lower median residual RMS" in sentence
    assert sentence in md and sentence in text


def test_significance_says_when_the_interval_contains_1() -> None:
    entry = {"name": "g04", "reference": "first-half", "segment": "second-half",
             "cm_median_ratio": 0.99, "cm_median_ratio_ci": [0.95, 1.04],
             "cm_std_ratio": 0.8, "cm_std_ratio_ci": [0.7, 0.9]}
    text = significance(entry)
    assert ("median ratio (Keck-style) 0.99 [0.95, 1.04] contains 1: no significant "
            "difference between first-half and second-half at 95 %") in text
    assert "std ratio (Keck-style) 0.80 [0.70, 0.90] excludes 1: first-half has the steadier" \
        in text
    assert significance({"name": "x", "reference": None, "segment": "s"}) is None
