"""Problems found by checks that span several fields, each with its own path.

A pydantic validator can only fail at its own location; a plan check (a schedule
against the frame rate, modes against the DM) wants to name the exact field. The check
raises one ``PydanticCustomError`` of type ``plan_problems`` whose context carries the
list of ``(relative path, message, value)``; ``aoctl.plan.errors`` expands it.
"""

from __future__ import annotations

from typing import Any

from pydantic_core import PydanticCustomError

Loc = tuple[str | int, ...]
PROBLEMS_TYPE = "plan_problems"


def dotted(loc: Loc) -> str:
    """``('datasets', 0, 'name')`` -> ``'datasets.0.name'``."""
    return ".".join(str(part) for part in loc)


def PlanProblems(problems: list[tuple[Loc, str, Any]]) -> PydanticCustomError:
    """The error to raise from a validator for several located problems at once."""
    text = "; ".join(f"{dotted(loc) or '<here>'}: {msg}" for loc, msg, _ in problems)
    return PydanticCustomError(PROBLEMS_TYPE, "{text}", {"text": text, "problems": problems})
