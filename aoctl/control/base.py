"""The one small interface every controller implements, and the loop's command history.

A controller receives, each frame, the residual measured by the WFS in its controlled
modes (``y``, nm, the paper's CM x (S - S_ref)) and returns the full modal DM command
vector (nm, every DM-space mode). ``start`` is called when the schedule hands the loop to
it, with the history so far, so a switch never makes the DM jump.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class CommandHistory:
    """Ring buffer of the last ``capacity`` modal command vectors (newest last), no copies.

    ``get(lag)`` is a view of c[t - lag] where c[t - 1] is the most recent push (lag 1).
    """

    def __init__(self, n_modes: int, capacity: int) -> None:
        self.capacity = capacity
        self._buf = np.zeros((2 * capacity, n_modes))
        self._end = capacity  # one past the newest row in the mirrored buffer
        self.count = 0

    def push(self, c: np.ndarray) -> None:
        """Append the newest command (written twice so every window is contiguous)."""
        i = self._end % self.capacity
        self._buf[i] = c
        self._buf[i + self.capacity] = c
        self._end = i + 1 + self.capacity
        self.count += 1

    def get(self, lag: int) -> np.ndarray:
        """c[t - lag] for lag >= 1 (zeros before the first push)."""
        return self._buf[self._end - lag]

    def window(self, n: int) -> np.ndarray:
        """The last ``n`` commands as an (n, n_modes) view, oldest first."""
        return self._buf[self._end - n : self._end]

    @property
    def latest(self) -> np.ndarray:
        """The most recent command (c[t - 1])."""
        return self.get(1)


class Controller(Protocol):
    """A causal map from measured residuals to DM commands, with a documented lifecycle."""

    name: str
    n_modes: int

    def start(self, history: CommandHistory) -> None:
        """Take over the loop; ``history.latest`` is the command on the DM now."""
        ...

    def step(self, y: np.ndarray) -> np.ndarray:
        """One frame: measured residual (n_modes,) -> new full command vector [nm]."""
        ...

    def settings(self) -> dict:
        """The paper's parameters of this controller, for tables and records."""
        ...
