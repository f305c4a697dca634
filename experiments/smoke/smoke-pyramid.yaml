# Smoke test (CI) of the diffractive pyramid: 1.2 s of simulated time on the KAON 303
# seven-layer profile with the paper's integrator settings (keck_nominal: g 0.4, leak
# 0.99, LO 1 / HO 0.4 at CoF 5 lambda/D, 300 modes), then EOF prediction from the
# integrator half. The sensor is the Fourier-optics modulated pyramid (24 points on a
# 5 lambda/D circle, 80x80 pupil samples binned to 40 px), calibrated by push-pull;
# optical gains are probed every 200 frames and compensated in the command matrix.
defaults:
  - system: keck_pywfs
  - atmosphere: kaon303
  - controller_defaults: keck_nominal
  - _self_

name: smoke-pyramid
description: Integrator then EOF on KAON 303, measured by the diffractive pyramid.
seed: 4
system:
  wfs:
    model: pyramid
    optical_gains: {every: 200, modes: 12, compensate: true}
target: {name: smoke-star, h_mag: 8.0}
record: {command_every: 10, map_every: 200, rerun: true}

datasets:
  - name: integrator-to-eof
    duration_frames: 1200
    controllers:
      integrator: {}                              # keck_nominal, as the paper runs it
      eof:
        kind: eof
        lag: 2
        order: 3
        alpha: 1.0
        m: 0.5
        gain: 0.2
        modes: 300
        train: previous_segment
        neighbourhood_pitch: 1.5
    schedule:
      - {at: 0.0, controller: integrator, label: integrator}
      - {at: 0.5, controller: eof, drop_frames: 50, label: eof}
