"""The simulator's configuration-only products through the calibration cache (``aoctl.cache``).

Each function here keys one product on exactly the inputs its builder reads and hands the
build itself to the caller's closure, so the builders stay as they are:

* ``kl_basis``: the KL modes (``modes.make_kl_basis``) of the grid and DM, for L0;
* ``calibration``: the push-pull interaction matrix, its pseudo-inverse and the reference
  slopes (``system.build_system``), keyed on the basis and the sensor fields that shape a
  noise-free measurement (for the diffractive pyramid also its FFT engine and the FFTW
  wisdom its plans came from);
* ``command_matrix`` / ``reduction``: CM_n and A_n per number of controlled modes;
* ``screen_operators`` (``screens.InfiniteScreen``): the extrusion operators A and B;
* ``screen_seed``: a screen's FFT-drawn first columns for a given generator state (the
  plan's seed), with the state the draw leaves the generator in;
* ``kl_mode_count`` (``modes.kl_mode_count``): the DM's KL mode count the plan check
  needs, from the grid and DM alone;
* ``functionals`` (``AOSystem.functionals``): the measured and true modal coefficients per
  nm of OPD, from the calibration;
* ``layer_functionals`` (``atmosphere.LayerStream``): those functionals in a frozen-flow
  layer's frame (points, pitch, wind direction);
* ``truth`` (``model_errors.build_truth``): the true DM of ``system.model_errors`` and its
  K, M and Q, keyed on the mis-registration and actuator-gain fields, the basis and what
  measures M (the calibration, for the aliasing linear sensor).

Where they are applied: docs/cache.md.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import asdict
from typing import Any

import numpy as np
from scipy import sparse

from ..cache import cached, key_of
from .config import SystemConfig
from .model_errors import InstrumentTruth
from .modes import ModalBasis

KL_CODE = ("aoctl.sim.modes", "aoctl.sim.turbulence", "aoctl.sim.grid", "aoctl.sim.dm")
CALIBRATION_CODE = ("aoctl.sim.system", "aoctl.sim.wfs", "aoctl.sim.pyramid",
                    "aoctl.sim.pyramid_fftw", "aoctl.sim.fftw")
SCREEN_CODE = ("aoctl.sim.screens", "aoctl.sim.turbulence")
LAYER_CODE = ("aoctl.sim.atmosphere",)
TRUTH_CODE = ("aoctl.sim.model_errors", "aoctl.sim.dm", "aoctl.sim.system")


def grid_dm_fields(cfg: SystemConfig) -> dict[str, Any]:
    """The fields ``make_grid`` and ``make_dm`` read."""
    return {"diameter_m": cfg.diameter_m, "pixels_across": cfg.wfs.pixels_across,
            "screen_oversampling": cfg.screen_oversampling, "obscuration": cfg.obscuration,
            "pupil": cfg.pupil, "actuators_across": cfg.dm.actuators_across,
            "coupling": cfg.dm.coupling, "illuminated_margin": cfg.dm.illuminated_margin}


def kl_mode_count(cfg: SystemConfig, build: Callable[[], int]) -> int:
    """The DM's KL mode count ``build()`` finds for the grid and DM of ``cfg``."""
    return int(cached("kl-mode-count", {"grid_dm": grid_dm_fields(cfg)},
                      lambda: {"n_modes": np.array(build(), dtype=np.int64)},
                      code=KL_CODE)["n_modes"])


def functionals(calibration_key: str, cfg: SystemConfig,
                build: Callable[[], np.ndarray]) -> np.ndarray:
    """``AOSystem.functionals`` for the calibration ``calibration_key`` (its CM and sensor,
    which also fix the basis and grid) and whether the WFS aliases."""
    fields = {"calibration": calibration_key, "model": cfg.wfs.model,
              "aliasing": cfg.wfs.aliasing}
    return cached("functionals", fields, lambda: {"w": build()},
                  code=("aoctl.sim.system",) + CALIBRATION_CODE)["w"]


def layer_functionals(points: np.ndarray, pitch: float, direction_deg: float,
                      functionals_nm: np.ndarray | dict[str, Any],
                      build: Callable[[], np.ndarray]) -> np.ndarray:
    """A frozen-flow layer's functionals in its frame (``LayerStream._map``'s W) for the
    pupil ``points``, ``pitch``, wind direction and the functionals (hashed; or their
    ``cache.array_field``, hashed once for all layers)."""
    fields = {"points": points, "pitch": pitch, "direction_deg": direction_deg,
              "functionals_nm": functionals_nm}
    return cached("layer-functionals", fields, lambda: {"W": build()}, code=LAYER_CODE)["W"]


def kl_basis(cfg: SystemConfig, L0: float, build: Callable[[], ModalBasis]
             ) -> tuple[ModalBasis, str]:
    """The KL basis ``build()`` makes for ``cfg`` and L0, and its cache key."""
    fields = {"grid_dm": grid_dm_fields(cfg), "L0_m": L0}
    arrays = cached("kl-basis", fields, lambda: asdict(build()), code=KL_CODE)
    return ModalBasis(**arrays), key_of("kl-basis", fields, code=KL_CODE)


def sensor_fields(cfg: SystemConfig, wfs: Any) -> dict[str, Any]:
    """The sensor fields a noise-free measurement depends on (not noise, flux, frame rate)."""
    w = cfg.wfs
    if w.model == "linear":
        return {"model": "linear"}  # the edge-gradient operator of the grid's pixels
    fields: dict[str, Any] = {
        "model": w.model, "wavelength_nm": w.wavelength_nm, "modulation_lod": w.modulation_lod,
        "modulation_points": w.modulation_point_count(), "pupil_sampling": w.pupil_sampling,
        "normalisation": w.normalisation, "engine": wfs.engine,
    }
    if wfs.engine == "fftw":  # measured plans: the wisdom decides the rounding
        from . import fftw

        path = fftw.wisdom_path()
        fields["fftw"] = fftw.version()
        fields["wisdom_sha256"] = (hashlib.sha256(path.read_bytes()).hexdigest()
                                   if path is not None and path.is_file() else None)
    return fields


def calibration(
    cfg: SystemConfig, wfs: Any, basis_key: str,
    build: Callable[[], tuple[np.ndarray, np.ndarray, np.ndarray | None]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, str]:
    """(D, CM, S_ref or None, key) from ``build()`` for the basis ``basis_key`` and sensor."""
    fields = {"basis": basis_key, "grid_dm": grid_dm_fields(cfg),
              "sensor": sensor_fields(cfg, wfs)}

    def arrays() -> dict[str, np.ndarray]:
        D, CM, ref = build()
        out = {"interaction": D, "command": CM}
        if ref is not None:
            out["reference_slopes"] = ref
        return out

    got = cached("calibration", fields, arrays, code=CALIBRATION_CODE)
    key = key_of("calibration", fields, code=CALIBRATION_CODE)
    return got["interaction"], got["command"], got.get("reference_slopes"), key


def command_matrix(calibration_key: str | None, D: np.ndarray, n_modes: int) -> np.ndarray:
    """CM_n = pinv(D_n) (cached when the system knows its calibration key)."""
    def build() -> dict[str, np.ndarray]:
        return {"cm": np.linalg.pinv(D[:, :n_modes])}

    if calibration_key is None:
        return build()["cm"]
    return cached("command-matrix", {"calibration": calibration_key, "n_modes": n_modes},
                  build, code=CALIBRATION_CODE)["cm"]


def reduction(calibration_key: str | None, D: np.ndarray, n_modes: int) -> np.ndarray:
    """A_n = pinv(D_n) D_rest (cached when the system knows its calibration key)."""
    def build() -> dict[str, np.ndarray]:
        return {"a": np.linalg.pinv(D[:, :n_modes]) @ D[:, n_modes:]}

    if calibration_key is None:
        return build()["a"]
    return cached("reduction", {"calibration": calibration_key, "n_modes": n_modes},
                  build, code=CALIBRATION_CODE)["a"]


def command_gram(calibration_key: str | None, command: np.ndarray) -> np.ndarray:
    """CM CM^T, the shape of the WFS noise's modal covariance (``AOSystem.noise_covariance``;
    a ~20 ms product of the loop's set-up), cached when the calibration key is known."""
    def build() -> dict[str, np.ndarray]:
        return {"g": command @ command.T}

    if calibration_key is None:
        return build()["g"]
    return cached("command-gram", {"calibration": calibration_key}, build,
                  code=CALIBRATION_CODE)["g"]


def screen_operators(ny: int, dx: float, r0: float, L0: float, block: int,
                     build: Callable[[], dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The extrusion operators (A, B, stencil) of a screen ``ny`` points across."""
    return cached("screen-operators",
                  {"ny": ny, "dx": dx, "r0": r0, "L0": L0, "block": block}, build,
                  code=SCREEN_CODE)


def screen_seed(ny: int, dx: float, r0: float, L0: float, ncols: int, state: dict[str, Any],
                build: Callable[[], dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """A screen's first ``ncols`` columns (FFT-drawn) for a generator in ``state``, and the
    generator's state after the draw (the same plan and seed give the same screens)."""
    return cached("screen-seed", {"ny": ny, "dx": dx, "r0": r0, "L0": L0, "ncols": ncols,
                                  "rng": state}, build, code=SCREEN_CODE)


def truth(cfg: SystemConfig, basis_key: str, calibration_key: str,
          build: Callable[[], InstrumentTruth]) -> InstrumentTruth:
    """The true DM ``build()`` makes (``system.model_errors``) for the basis ``basis_key``.

    Keyed on the fields ``build_truth`` reads: the mis-registration and the actuator gains
    (not the POL's assumed delay, optical gains or reading), the grid and DM, the basis and
    what measures M: the calibration (CM and sensor) for the linear sensor with aliasing,
    the KL projection without, nothing for the diffractive pyramid (M is None).
    """
    me = cfg.model_errors
    if cfg.wfs.model == "pyramid":
        measure: dict[str, Any] | None = None
    elif cfg.wfs.aliasing:
        measure = {"aliasing": True, "calibration": calibration_key}
    else:
        measure = {"aliasing": False}
    fields = {"misregistration": me.misregistration.model_dump(mode="json"),
              "actuator_gain_rms": me.actuator_gain_rms,
              "actuator_gain_mean": me.actuator_gain_mean,
              "actuator_gain_seed": me.actuator_gain_seed,
              "grid_dm": grid_dm_fields(cfg), "basis": basis_key, "measure": measure}

    def arrays() -> dict[str, np.ndarray]:
        t = build()
        infl = t.influence.tocsr()
        out = {"positions": t.positions, "actuator_gains": t.actuator_gains,
               "influence_data": infl.data, "influence_indices": infl.indices,
               "influence_indptr": infl.indptr, "influence_shape": np.array(infl.shape),
               "shapes": t.shapes, "K": t.K, "Q": t.Q}
        if t.M is not None:
            out["M"] = t.M
        return out

    got = cached("truth", fields, arrays, code=TRUTH_CODE)
    influence = sparse.csr_matrix(
        (got["influence_data"], got["influence_indices"], got["influence_indptr"]),
        shape=tuple(int(n) for n in got["influence_shape"]))
    return InstrumentTruth(got["positions"], got["actuator_gains"], influence, got["shapes"],
                           got["K"], got.get("M"), got["Q"])
