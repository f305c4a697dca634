# Bench rehearsal with the integrator only (20 s of simulated time, 20000 frames):
# the KAON 303 profile (Neyman 2004) the paper plays on the Keck II bench, and a guide
# star of H = 6.1 like HIP 117578 (van Kooten et al. 2021, Sec. 5.2).
#
#   aoctl run experiments/bench-integrator.yaml
#   aoctl run experiments/bench-integrator.yaml atmosphere.r0_m=0.12 --length-scale 0.1
defaults:
  - system: keck_pywfs
  - atmosphere: kaon303
  - target: hip117578
  - controller_defaults: keck_nominal
  - _self_

name: bench-integrator
description: >
  Keck II PyWFS leaky integrator on KAON 303 turbulence. Dataset "g04" runs g = 0.4
  throughout; its two halves are compared like a switch would be, so their ratio (about 1)
  shows the statistical spread of a 5 s comparison. Dataset "g04-to-g03" switches the
  gain from 0.4 to 0.3 half way through, the way a night switches to the predictor.
seed: 20210727

datasets:
  - name: g04
    duration_s: 10.0
    controllers:
      integrator: {gain: 0.4}
    schedule:
      - {at: 0.0, controller: integrator, label: first-half}
      - {at: 0.5, controller: integrator, label: second-half}   # null test: same controller
  - name: g04-to-g03
    duration_s: 10.0
    controllers:
      integrator: {gain: 0.4}
      integrator-g03: {kind: integrator, gain: 0.3}
    schedule:
      - {at: 0.0, controller: integrator, label: g04}
      - {at: 0.5, controller: integrator-g03, drop_frames: 50, label: g03}
