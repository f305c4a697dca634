"""The pyramid's two FFT engines: FFTW plans run from numba kernels (``pyramid_fftw``) and
scipy.fft (``pyramid``), the engine choice, the plans' checks and the wisdom file.

Equivalence tolerance: both engines compute the same sums in float32 (eps 6e-8); FFTs of
length 192 round at ~log2(192) eps ~ 5e-7 and a pixel sums 4 samples x up to 96 points,
so they may differ by ~1e-6 of the brightest pixel. 1e-5 leaves a margin of 10 and still
fails on any error in a mask, a normalisation, a share or the binning, which moves pixels
by 1e-3 or more.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aoctl.sim import fftw
from aoctl.sim.config import WFSConfig
from aoctl.sim.grid import make_grid
from aoctl.sim.pyramid import DiffractivePyramid

ROOT = Path(__file__).resolve().parents[1]
REL_TOL = 1e-5  # see the module docstring

needs_fftw = pytest.mark.skipif(not fftw.available(), reason="FFTW (pyFFTW) or numba missing")


@pytest.fixture(scope="module")
def grid():
    return make_grid(10.0, 40, 1, 0.24)


def pair(grid, **kw):
    """The same pyramid on both engines."""
    out = []
    for engine in ("fftw", "scipy"):
        cfg = WFSConfig(model="pyramid", fft_engine=engine,
                        **{k: v for k, v in kw.items() if k not in ("offsets", "weights")})
        out.append(DiffractivePyramid(grid, cfg, 1000.0, offsets=kw.get("offsets"),
                                      weights=kw.get("weights")))
    return out


def turbulent_opd(pyr: DiffractivePyramid, rms_nm: float, seed: int) -> np.ndarray:
    """Smooth random OPD on the pupil samples (white noise low-passed to ~8 cycles)."""
    rng = np.random.default_rng(seed)
    white = rng.standard_normal((pyr.N, pyr.N))
    f = np.fft.fftfreq(pyr.N)[:, None] ** 2 + np.fft.fftfreq(pyr.N)[None] ** 2
    smooth = np.fft.ifft2(np.fft.fft2(white) * np.exp(-f / (8.0 / pyr.N) ** 2)).real
    opd = smooth.ravel()[pyr.pupil_index]
    return opd * rms_nm / opd.std()


@needs_fftw
@pytest.mark.parametrize("points", [24, 96])
@pytest.mark.parametrize("rms_nm", [30.0, 400.0])
def test_engines_give_the_same_images(grid, points, rms_nm):
    fast, ref = pair(grid, modulation_points=points)
    assert (fast.engine, ref.engine) == ("fftw", "scipy")
    opd = turbulent_opd(fast, rms_nm, seed=points)
    a, b = fast.images(opd), ref.images(opd)
    assert a.shape == b.shape == (4, grid.valid_pixels.shape[0])
    assert np.max(np.abs(a - b)) <= REL_TOL * np.max(b)
    assert abs(a.sum() / b.sum() - 1) < REL_TOL
    for p in (fast, ref):
        p.close()


@needs_fftw
def test_engines_agree_for_weighted_offsets_and_a_single_share(grid):
    rng = np.random.default_rng(3)
    offsets = rng.uniform(-15, 15, (7, 2))  # all d_y distinct: one point per stage-1 row
    weights = rng.uniform(0.1, 1.0, 7)
    for offs, w in ((offsets, weights), (np.array([[3.3, -2.1], [-3.3, -2.1]]), None)):
        fast, ref = pair(grid, offsets=offs, weights=w)
        opd = turbulent_opd(fast, 150.0, seed=4)
        a, b = fast.images(opd), ref.images(opd)
        assert np.max(np.abs(a - b)) <= REL_TOL * np.max(b)
        for p in (fast, ref):
            p.close()


@needs_fftw
def test_fftw_images_do_not_depend_on_the_thread_count(grid):
    cfg = WFSConfig(model="pyramid", modulation_points=24, fft_engine="fftw")
    one = DiffractivePyramid(grid, cfg, 1000.0, threads=1)
    two = DiffractivePyramid(grid, cfg, 1000.0, threads=2)
    opd = turbulent_opd(one, 200.0, seed=5)
    np.testing.assert_array_equal(one.images(opd), two.images(opd))
    one.close()
    two.close()


@needs_fftw
def test_auto_picks_fftw_and_falls_back_to_scipy_with_a_warning(grid, monkeypatch):
    cfg = WFSConfig(model="pyramid", modulation_points=8)
    p = DiffractivePyramid(grid, cfg, 1000.0)
    assert p.engine == "fftw"
    p.close()
    monkeypatch.setattr(fftw, "available", lambda: False)
    with pytest.warns(RuntimeWarning, match="scipy.fft"):
        p = DiffractivePyramid(grid, cfg, 1000.0)
    assert p.engine == "scipy"
    p.close()
    with pytest.raises(ValueError, match="fft_engine: fftw"):
        DiffractivePyramid(grid, cfg.model_copy(update={"fft_engine": "fftw"}), 1000.0)


def test_plans_refuse_arrays_they_cannot_plan():
    if not fftw.available():
        pytest.skip("FFTW missing")
    plans = fftw.Plans()
    a = fftw.aligned((8, 16))
    with pytest.raises(ValueError, match="same shape"):
        plans.add(a, fftw.aligned((16, 8)), 0, fftw.FORWARD)
    with pytest.raises(ValueError, match="complex64"):
        b = np.zeros((8, 16), dtype=np.complex128)
        plans.add(b, b, 0, fftw.FORWARD)
    p = plans.add(a, a, 1, fftw.BACKWARD)
    a[:] = 0
    a[:, 0] = 1  # a delta per row -> all ones after the unnormalised transform
    plans.execute(p)
    np.testing.assert_allclose(a, 1.0)
    plans.destroy()


def test_aligned_arrays_start_on_the_boundary_and_are_zero():
    for shape in ((3,), (5, 7), (192, 192)):
        a = fftw.aligned(shape)
        assert a.ctypes.data % fftw.ALIGNMENT == 0 and a.shape == shape
        assert a.flags.c_contiguous and not a.any()


SCRIPT = """
import hashlib, numpy as np
from aoctl.sim.config import WFSConfig
from aoctl.sim.grid import make_grid
from aoctl.sim.pyramid import DiffractivePyramid
grid = make_grid(10.0, 16, 1, 0.24)
p = DiffractivePyramid(grid, WFSConfig(model="pyramid", pixels_across=16, fft_engine="fftw"),
                       1000.0)
opd = np.random.default_rng(1).standard_normal(p.n_illuminated) * 300.0
print(hashlib.sha256(p.images(opd).tobytes()).hexdigest())
"""


@needs_fftw
def test_the_wisdom_file_gives_the_same_numbers_in_every_process(tmp_path):
    # the default place (no AOCTL_FFTW_WISDOM): $XDG_CACHE_HOME/aoctl/; the timeout also
    # catches a planner that deadlocks on its own lock
    env = {k: v for k, v in os.environ.items() if k != "AOCTL_FFTW_WISDOM"}
    env.update(XDG_CACHE_HOME=str(tmp_path), PYTHONPATH=str(ROOT))
    digests = []
    for _ in range(2):
        res = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                             env=env, cwd=ROOT, timeout=300)
        assert res.returncode == 0, res.stderr
        digests.append(res.stdout.strip())
        (wisdom,) = (tmp_path / "aoctl").glob("fftw-wisdom-*.txt")
        assert wisdom.read_text().startswith("(fftw-")
    assert digests[0] == digests[1] and len(digests[0]) == 64
    assert hashlib.sha256(b"").hexdigest() not in digests
    assert not list((tmp_path / "aoctl").glob(".wisdom-*"))  # no temporary file left


@needs_fftw
def test_fftw_engine_refuses_wrong_sizes_and_use_after_close(grid):
    p = DiffractivePyramid(grid, WFSConfig(model="pyramid", modulation_points=8), 1000.0)
    for n in (p.n_illuminated - 1, p.n_illuminated + 1):
        with pytest.raises(ValueError, match="shape"):
            p.images(np.zeros(n))
    assert p.images(np.zeros(p.n_illuminated)).shape == (4, grid.valid_pixels.shape[0])
    p.close()
    with pytest.raises(RuntimeError, match="closed"):
        p.images(np.zeros(p.n_illuminated))
    p.close()  # closing twice is harmless
