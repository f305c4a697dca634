"""The integrator's wind-driven halo lies along the wind (Cantalloube et al. 2018).

A single frozen-flow layer at 20 m/s and a low-gain integrator: the servo-lag residual is
largest for spatial frequencies parallel to the wind (temporal frequency v . f), so the
coronagraphic halo at 3-8 lambda/D is elongated along the wind direction, not across it.
"""

from __future__ import annotations

import numpy as np
import pytest

from aoctl.control.config import IntegratorConfig
from aoctl.control.integrator import LeakyIntegrator
from aoctl.plan.schema import ScienceConfig
from aoctl.science import ScienceSession, halo_anisotropy
from aoctl.sim.atmosphere import Atmosphere
from aoctl.sim.config import AtmosphereConfig, Layer, SystemConfig
from aoctl.sim.loop import ClosedLoop, Recording, Segment
from aoctl.sim.system import build_system


@pytest.fixture(scope="module")
def keck():
    return build_system(SystemConfig(), 30.0)


def _halo(system, direction_deg: float, seed: int = 5) -> np.ndarray:
    atm_cfg = AtmosphereConfig(r0_m=0.16, L0_m=30.0, layers=[
        Layer(cn2_fraction=1.0, wind_speed_ms=20.0, wind_direction_deg=direction_deg)])
    atm = Atmosphere(atm_cfg, system.grid.xy, system.grid.pitch,
                     system.functionals.astype(np.float32), 1000.0,
                     np.random.default_rng(seed))
    gains = system.modal_gains(300, 0.1, 1.0, 1.0, 5.0)

    def integrator():
        return LeakyIntegrator(IntegratorConfig(gain=0.1, modes=300), gains,
                               system.n_modes_max)

    cfg = ScienceConfig(enabled=True, band="K", exposure_s=0.5, coadds=2, every_frames=10)
    session = ScienceSession(cfg, system, [(0, 3000, 0, "integrator")], 1000.0,
                             np.random.default_rng(seed), r0_m=0.16, wind_speed_ms=20.0)
    loop = ClosedLoop(system, atm, 8.0, np.random.default_rng(seed + 1), Recording(0, 0),
                      **session.loop_hooks())
    loop.settle(integrator(), 500)
    session.reset()
    for _ in loop.run([Segment(0, 3000, integrator())]):
        pass
    res = session.results()
    assert res.segment(0)["n_exposures"] == 3
    return np.mean([e.image for e in res.kept(0)], axis=0)


@pytest.mark.parametrize("direction", [0.0, 90.0])
def test_wind_driven_halo_is_elongated_along_the_wind(keck, direction):
    img = _halo(keck, direction)
    along = halo_anisotropy(img, 3.0, direction, 3.0, 8.0)
    across = halo_anisotropy(img, 3.0, direction + 90.0, 3.0, 8.0)
    assert along > 2.0  # measured ~3 for both directions
    assert across < 0.5
