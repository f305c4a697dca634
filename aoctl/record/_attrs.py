"""Encode plain Python values as HDF5 attributes and decode them back.

Scalars and strings are stored as they are; anything else (dicts, lists, None) is stored
as JSON text and its key is listed in the ``json_attrs`` attribute, so a reader knows
exactly which strings to decode.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

JSON_KEYS_ATTR = "json_attrs"
_SCALARS = (str, bool, int, float, np.integer, np.floating, np.bool_)


def to_json(value: Any) -> str:
    """JSON text for ``value``; numpy scalars/arrays and paths become plain values."""
    return json.dumps(value, default=_json_default, sort_keys=True)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)


def write_attrs(attrs: Any, values: Mapping[str, Any]) -> None:
    """Write ``values`` into an h5py ``AttributeManager``."""
    json_keys = set(_json_keys(attrs))
    for key, value in values.items():
        if key == JSON_KEYS_ATTR:
            raise ValueError(f"attribute name {JSON_KEYS_ATTR!r} is reserved")
        if isinstance(value, _SCALARS):
            attrs[key] = value
            json_keys.discard(key)
        else:
            attrs[key] = to_json(value)
            json_keys.add(key)
    attrs[JSON_KEYS_ATTR] = to_json(sorted(json_keys))


def read_attrs(attrs: Any) -> dict[str, Any]:
    """Plain dict of an h5py ``AttributeManager``, JSON attributes decoded."""
    json_keys = set(_json_keys(attrs))
    out: dict[str, Any] = {}
    for key, value in attrs.items():
        if key == JSON_KEYS_ATTR:
            continue
        value = plain(value)
        out[key] = json.loads(value) if key in json_keys else value
    return out


def _json_keys(attrs: Any) -> list[str]:
    if JSON_KEYS_ATTR not in attrs:
        return []
    return list(json.loads(plain(attrs[JSON_KEYS_ATTR])))


def plain(value: Any) -> Any:
    """A value read from HDF5 as a plain Python value (bytes decoded, numpy scalars unwrapped)."""
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value
