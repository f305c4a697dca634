"""Plans are data: no object instantiation, no reaching outside the plan.

Hydra and OmegaConf can build objects from ``_target_`` keys and resolve values from
the environment (``${oc.env:HOME}``) or Hydra's runtime (``${hydra:...}``). aoctl does
neither: those keys and any resolver interpolation are refused; plain references to
other plan keys (``${atmosphere.r0_m}``) are allowed.
"""

from __future__ import annotations

import re
from typing import Any

from aoctl.plan.problems import Loc

FORBIDDEN_KEYS = frozenset({"_target_", "_call_", "_partial_", "_args_"})
#: A plain node reference: ``${a.b}``, ``${..a}``, ``${a[0]}``; no ``:`` (resolver), no nesting.
_REFERENCE = re.compile(r"\$\{\s*[A-Za-z0-9_.\[\]-]+\s*\}")


def interpolation_problem(text: str) -> str | None:
    """Why ``text`` may not appear in a plan, or None when it is safe."""
    if "${" not in text or "${" not in _REFERENCE.sub("", text):
        return None
    return (
        "only plain references to other plan keys such as ${atmosphere.r0_m} are allowed; "
        "resolvers (${oc.env:...}, ${hydra:...}) reach outside the plan"
    )


def unsafe(data: Any, loc: Loc = ()) -> list[tuple[Loc, str, Any]]:
    """Every forbidden key and interpolation in nested dicts / lists, with its path."""
    out: list[tuple[Loc, str, Any]] = []
    if isinstance(data, dict):
        for key, value in data.items():
            if key in FORBIDDEN_KEYS:
                out.append(
                    (
                        loc + (key,),
                        "plans are data: keys that build objects "
                        f"({', '.join(sorted(FORBIDDEN_KEYS))}) are not allowed",
                        value,
                    )
                )
            elif isinstance(key, str) and interpolation_problem(key):
                out.append((loc + (key,), "interpolation in a key is not allowed", key))
            out += unsafe(value, loc + (key,))
    elif isinstance(data, list | tuple):
        for i, value in enumerate(data):
            out += unsafe(value, loc + (i,))
    elif isinstance(data, str):
        why = interpolation_problem(data)
        if why:
            out.append((loc, why, data))
    return out
