"""Control laws that turn a prediction into a DM command (in place, modal coordinates).

Sign convention (as in ``integrator.py``): ``y`` is the measured residual, wavefront minus
DM (the paper's CM x (S - S_ref) with Keck's sign folded in), so the leaky integrator
(Eq. leaky_int) reads c(t) = k c(t-1) + g_i y(t). ``v`` is the predicted POL command, i.e.
the full disturbance d in the controlled modes ``lag`` frames ahead (V_pred in the paper).
``c`` holds the previous command c(t-1) on entry (all DM modes) and the new one on exit.
Uncontrolled modes (beyond ``v``) get no prediction and no measurement.

* ``integrator``: Eq. leaky_int, the law while no prediction is applied.
* ``semi_open_loop`` (Eq. open_loop): c(t) = m v + (1 - m)(k c(t-1) + g_i y(t)). The paper's
  V^int(t-1) is the previous DM command: the integrator term is "the same as Eq. leaky_int"
  acting on the slopes that "now encode the residuals of the predictor"; with a separate
  integrator state the correction would only reach m of the disturbance. A fixed point of
  c = d (with k = 1) needs exactly this reading. m = 1 or g = 0 gives a pure predictor
  (m v + (1 - m) k c(t-1) for g = 0).
* ``closed_loop`` (Eq. pred_closed, derived in docs/controllers.md): integral action on the
  predicted error e_hat = v - c(t-1) (Eq. error with d replaced by its prediction):
  c(t) = k c(t-1) + g_i (v - c(t-1)) = (k - g_i) c(t-1) + g_i v.
"""

from __future__ import annotations

import numpy as np


def integrator(c: np.ndarray, y: np.ndarray, gains: np.ndarray, leak: float) -> np.ndarray:
    """c <- k c + g_i y on the controlled modes; the leak acts on every mode."""
    n = y.shape[0]
    c *= leak
    c[:n] += gains * y
    return c


def semi_open_loop(c: np.ndarray, v: np.ndarray, y: np.ndarray, gains: np.ndarray,
                   leak: float, m: float) -> np.ndarray:
    """Eq. open_loop: c <- m v + (1 - m)(k c + g_i y) (v = 0 on uncontrolled modes)."""
    n = v.shape[0]
    c *= (1.0 - m) * leak
    c[:n] += (1.0 - m) * gains * y + m * v
    return c


def closed_loop(c: np.ndarray, v: np.ndarray, gains: np.ndarray, leak: float) -> np.ndarray:
    """Eq. pred_closed (consistent signs): c <- k c + g_i (v - c), i.e. (k - g_i) c + g_i v."""
    n = v.shape[0]
    c[:n] *= leak - gains
    c[:n] += gains * v
    c[n:] *= leak
    return c
