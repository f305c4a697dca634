# Smoke test (CI) of the science camera: 3 s on the paper's single-layer bench turbulence,
# NIRC2-like L'-band vortex images summed into short exposures (0.1 s x 3 coadds instead of
# the paper's 0.3 s x 90, to fit a smoke test), integrator gain 0.4 then 0.2 half way
# through, so the summary gets the contrast columns of the paper's Table 1 with intervals.
defaults:
  - system: keck_pywfs
  - atmosphere: bench_single_layer
  - controller_defaults: keck_nominal
  - _self_

name: smoke-science
description: L' vortex exposures, integrator gain 0.4 -> 0.2, single-layer bench turbulence.
seed: 2
target: {name: bench-source, h_mag: 6.1}
record: {command_every: 20, map_every: 250, rerun: true}
science: {enabled: true, band: Lp, exposure_s: 0.1, coadds: 3}

datasets:
  - name: gain-switch
    duration_frames: 3600
    controllers:
      integrator: {gain: 0.4}
      integrator-g02: {kind: integrator, gain: 0.2}
    schedule:
      - {at: 0.0, controller: integrator, label: g04}
      - {at: 0.5, controller: integrator-g02, drop_frames: 20, label: g02}
