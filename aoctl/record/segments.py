"""The schedule segments of a dataset as recorders store them.

A segment is a plain dict; :func:`normalise_segments` fills defaults and resolves
``compare_to`` (an index, a label or ``None``) to the index of the reference segment,
so every reader sees the same table.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

SEGMENT_KEYS = (
    "index", "label", "controller", "start", "stop", "drop_frames", "compare_to", "settings",
)
_DEFAULT = object()


def normalise_segments(segments: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Segments with every key of ``SEGMENT_KEYS``; ``compare_to`` an index or ``None``.

    Missing ``index`` is the position, missing ``label`` the controller name, missing
    ``compare_to`` the segment before (``None`` for the first), as in the plan contract.
    """
    out: list[dict[str, Any]] = []
    explicit = [seg.get("label") for seg in segments]
    controllers = [str(seg.get("controller", "")) for seg in segments]
    for position, seg in enumerate(segments):
        index = int(seg.get("index", position))
        if index != position:
            raise ValueError(f"segments[{position}].index must be {position}. Got {index} instead.")
        controller = str(seg.get("controller", ""))
        start, stop = int(seg["start"]), int(seg["stop"])
        if stop < start:
            raise ValueError(f"segments[{position}]: stop {stop} is before start {start}.")
        out.append({
            "index": index,
            "label": explicit[position] or _default_label(position, controllers, explicit),
            "controller": controller,
            "start": start,
            "stop": stop,
            "drop_frames": int(seg.get("drop_frames") or 0),
            "compare_to": seg.get("compare_to", _DEFAULT),
            "settings": _plain_settings(seg.get("settings")),
        })
    labels = [s["label"] for s in out]
    for seg in out:
        seg["compare_to"] = _resolve(seg["compare_to"], seg["index"], labels)
    return out


def _plain_settings(settings: Any) -> dict[str, Any]:
    """Controller settings as a plain dict (pydantic models are dumped)."""
    if settings is None:
        return {}
    if hasattr(settings, "model_dump"):
        return settings.model_dump(mode="json")
    return dict(settings)


def _default_label(index: int, controllers: list[str], explicit: list[Any]) -> str:
    """The controller name if no other segment has it, else ``<controller>-<index>``."""
    name = controllers[index] or "segment"
    if controllers.count(name) == 1 and name not in explicit:
        return name
    return f"{name}-{index}"


def _resolve(ref: Any, index: int, labels: list[str]) -> int | None:
    if ref is _DEFAULT:
        return index - 1 if index > 0 else None
    if ref is None:
        return None
    if isinstance(ref, str) and not ref.lstrip("-").isdigit():
        if labels.count(ref) != 1:
            raise ValueError(
                f"segments[{index}].compare_to must name exactly one segment label. "
                f"Got {ref!r} (labels: {labels}) instead."
            )
        ref_index = labels.index(ref)
    else:
        ref_index = int(ref)
    if not 0 <= ref_index < len(labels) or ref_index == index:
        raise ValueError(
            f"segments[{index}].compare_to must be another segment's index in "
            f"[0, {len(labels) - 1}]. Got {ref!r} instead."
        )
    return ref_index
