"""Expand sweep overrides (``a=1,2``, ``choice()``, ``range()``, ``glob()``) into points.

The grammar is Hydra's own: overrides are parsed by Hydra's ``OverridesParser`` and
expanded the way Hydra's basic sweeper does (the cartesian product of the swept keys, in
the order given; each point's overrides keep the order of the command line). Two
deliberate differences: float ``range()`` values are rounded to 12 significant digits
(Hydra gives ``0.30000000000000004``) with a note, and sweeps that cannot make a stable,
finite list of points (``interval()``, ``shuffle()``, an empty range, a value given twice,
a key given twice) are refused with a message naming the override.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from aoctl.plan import PlanError
from aoctl.plan.loader import parse_overrides

#: A sweep this large is almost certainly a typo (``range(0, 1e6)``).
MAX_POINTS = 100_000
SIGNIFICANT_DIGITS = 12


@dataclass(frozen=True)
class Axis:
    """One swept key: the override key (with any ``+`` / ``~`` prefix) and its values."""

    key: str
    values: tuple[str, ...]

    @property
    def path(self) -> str:
        """The key without its ``+`` / ``++`` / ``~`` prefix."""
        return self.key.lstrip("+~")


@dataclass(frozen=True)
class Expansion:
    """Base overrides (one value each), the swept axes and every point's override list."""

    base: tuple[str, ...]
    axes: tuple[Axis, ...]
    points: tuple[tuple[str, ...], ...]
    notes: tuple[str, ...] = field(default=())

    def assignments(self, index: int) -> dict[str, str]:
        """``{axis key: value}`` of point ``index``."""
        values = dict(o.split("=", 1) for o in self.points[index] if "=" in o)
        return {axis.key: values[axis.key] for axis in self.axes}


def expand(overrides: Sequence[str], conf: Path | None = None) -> Expansion:
    """Hydra's expansion of ``overrides`` into single-valued override lists, one per point.

    ``conf`` is the config-group folder used for ``glob()`` (default: aoctl's ``conf/``).
    Raises ``PlanError`` naming the override for anything that cannot be expanded.
    """
    parsed, problems = parse_overrides(overrides)
    if problems:
        raise PlanError(problems)

    lists: list[list[str]] = []
    axes: list[Axis] = []
    base: list[str] = []
    notes: list[str] = []
    seen: dict[str, str] = {}
    for text, override in parsed:
        key = override.get_key_element()
        if override.key_or_group in seen:
            problems.append(
                f"override {text!r}: {override.key_or_group} is already set by "
                f"{seen[override.key_or_group]!r}; give each key once"
            )
            continue
        seen[override.key_or_group] = text
        if not override.is_sweep_override():
            single = key if override.value_type is None else (
                f"{key}={override.get_value_element_as_str()}"
            )
            base.append(single)
            lists.append([single])
            continue
        try:
            values = _sweep_values(text, override, conf, notes)
        except PlanError as exc:
            problems += exc.problems
            continue
        axes.append(Axis(key, tuple(values)))
        lists.append([f"{key}={v}" for v in values])
    if problems:
        raise PlanError(problems)
    count = math.prod(len(axis.values) for axis in axes)
    if count > MAX_POINTS:
        raise PlanError(
            f"the sweep has {count} points, more than the {MAX_POINTS} allowed "
            f"({' x '.join(f'{len(a.values)} {a.key}' for a in axes)})"
        )
    points = tuple(tuple(p) for p in itertools.product(*lists))
    return Expansion(tuple(base), tuple(axes), points, tuple(notes))


def _sweep_values(text: str, override, conf: Path | None, notes: list[str]) -> list[str]:
    from hydra.core.override_parser.types import ChoiceSweep, Glob, RangeSweep, Transformer

    value = override.value()
    if override.is_interval_sweep():
        raise PlanError(
            f"override {text!r}: interval() is a continuous range for optimising sweepers; "
            "give a list (a=1,2), choice() or range()"
        )
    if isinstance(value, ChoiceSweep | RangeSweep) and value.shuffle:
        raise PlanError(
            f"override {text!r}: shuffle() would change the points' order from run to run "
            "(and break resuming); give the values in a fixed order"
        )
    if isinstance(value, Glob):
        values = _glob(text, override.key_or_group, value, conf)
    elif isinstance(value, RangeSweep):
        raw = list(override.sweep_iterator())
        rounded = [_round(v) for v in raw]
        if any(isinstance(v, float) for v in raw):
            changed = [(a, b) for a, b in zip(raw, rounded, strict=True) if a != b]
            example = f" ({changed[0][0]!r} -> {changed[0][1]!r})" if changed else ""
            stop, step = value.stop, value.step or 1
            past = [v for v in rounded if (v - stop) * step >= 0]
            beyond = (f"; Hydra's float range also gives {', '.join(map(str, past))}, "
                      f"at or past the stop {stop}" if past else "")
            notes.append(
                f"override {text!r}: float range() values are rounded to "
                f"{SIGNIFICANT_DIGITS} significant digits{example}{beyond}; a list "
                f"({override.get_key_element()}=0.1,0.2,...) says exactly what runs"
            )
        values = [Transformer.str(v) for v in rounded]
    else:
        values = list(override.sweep_string_iterator())
    if not values:
        raise PlanError(f"override {text!r}: the sweep gives no values")
    duplicates = sorted({v for v in values if values.count(v) > 1})
    if duplicates:
        raise PlanError(
            f"override {text!r}: gives {', '.join(duplicates)} more than once; "
            "each value makes one point"
        )
    return values


def _round(value):
    if isinstance(value, float) and math.isfinite(value):
        return float(f"{value:.{SIGNIFICANT_DIGITS}g}")
    return value


def _glob(text: str, group: str, glob, conf: Path | None) -> list[str]:
    """``glob()`` over the options of a config group (its ``*.yaml`` files)."""
    from aoctl.plan import conf_dir

    root = conf or conf_dir()
    folder = root / group
    if not folder.is_dir() or group.startswith((".", "/")) or ".." in group.split("/"):
        groups = sorted(p.name for p in root.iterdir() if p.is_dir() and p.name[0] not in "._")
        raise PlanError(
            f"override {text!r}: glob() picks options of a config group, and {group!r} is "
            f"not one (groups: {', '.join(groups) or 'none'})"
        )
    options = sorted(p.stem for p in folder.glob("*.yaml"))
    chosen = glob.filter(options)
    if not chosen:
        raise PlanError(
            f"override {text!r}: matches no option of group {group!r} "
            f"(options: {', '.join(options) or 'none'})"
        )
    return chosen
