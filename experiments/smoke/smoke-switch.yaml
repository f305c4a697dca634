# Smoke test (CI): 1.5 s of simulated time on the paper's single-layer bench turbulence.
# One dataset switches controller half way through, the way a night switches from the
# integrator to a predictor (van Kooten et al. 2021, Sec. 5.2), here integrator gain
# 0.4 -> 0.2 so the schedule is exercised before the predictors exist.
defaults:
  - system: keck_pywfs
  - atmosphere: bench_single_layer
  - controller_defaults: keck_nominal
  - _self_

name: smoke-switch
description: Integrator gain 0.4 then 0.2 on single-layer bench turbulence (r0 16 cm, 15 m/s).
seed: 1
target: {name: bench-source, h_mag: 8.0}
record: {command_every: 10, map_every: 100, rerun: true}

datasets:
  - name: gain-switch
    duration_frames: 1500
    controllers:
      integrator: {gain: 0.4}                      # keck_nominal with g = 0.4
      integrator-g02: {kind: integrator, gain: 0.2}
    schedule:
      - {at: 0.0, controller: integrator, label: g04}
      - {at: 0.5, controller: integrator-g02, drop_frames: 50, label: g02}  # compared to g04
