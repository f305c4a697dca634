# Smoke test (CI) of the predictors: 3 s of simulated time on the paper's single-layer
# bench turbulence (r0 16 cm, 15 m/s; van Kooten et al. 2021, Sec. 4), bright source.
# Each dataset switches from the integrator to a predictor half way through and drops the
# frames right after the switch, as the night plan of Sec. 5.2 does:
#   eof-switch:    EOF (Eq. EOF) trained on the integrator half; each actuator predicted
#                  from its neighbours within 1.5 pitches (short training needs few
#                  regressors), lag 2 for the 1.7-frame delay, semi-open-loop mixing.
#   rlmmse-switch: RLMMSE (Eqs. auto_update, cross_update) started from the integrator
#                  half and updated with every frame (block Woodbury every 64 frames),
#                  regularised towards the last POL frame.
defaults:
  - system: keck_pywfs
  - atmosphere: bench_single_layer
  - controller_defaults: keck_nominal
  - _self_

name: smoke-predictors
description: Integrator -> EOF and integrator -> RLMMSE on single-layer bench turbulence.
seed: 1
target: {name: bench-source, h_mag: 5.0}
record: {command_every: 10, map_every: 500, rerun: true}

datasets:
  - name: eof-switch
    duration_frames: 1500
    controllers:
      integrator: {gain: 0.4}
      eof:
        kind: eof
        lag: 2
        order: 5
        alpha: 1.0
        m: 0.5
        gain: 0.2
        modes: 300
        train: previous_segment
        neighbourhood_pitch: 1.5
    schedule:
      - {at: 0.0, controller: integrator, label: integrator}
      - {at: 0.5, controller: eof, drop_frames: 50, label: eof}
  - name: rlmmse-switch
    duration_frames: 1500
    controllers:
      integrator: {gain: 0.4}
      rlmmse:
        kind: rlmmse
        lag: 2
        order: 2
        alpha: 1.0e+6
        prior: persistence      # alpha pulls towards w_hat(t + 2) = w(t): 750 frames are few
        forgetting: 1.0
        warmup_frames: 0
        block: 64
        m: 0.5
        gain: 0.2
        modes: 300
        train: previous_segment
    schedule:
      - {at: 0.0, controller: integrator, label: integrator}
      - {at: 0.5, controller: rlmmse, drop_frames: 50, label: rlmmse}
