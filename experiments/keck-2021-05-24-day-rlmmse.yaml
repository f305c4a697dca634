# Daytime bench test of May 24 2021 with the recursive LMMSE predictor (van Kooten et al.
# 2021, Sec. 4, Fig. 1): single-layer turbulence played on the DM, RLMMSE switched on and
# off in turns (the orange shaded periods of Fig. 1).
#
#   aoctl run experiments/keck-2021-05-24-day-rlmmse.yaml --out runs
#   aoctl run experiments/keck-2021-05-24-day-rlmmse.yaml --length-scale 0.1   # rehearsal
#   # regimes where prediction should not help (docs/reproduction.md):
#   aoctl run experiments/keck-2021-05-24-day-rlmmse.yaml atmosphere.r0_m=0.3 \
#       atmosphere.layers.0.wind_speed_ms=2     # slow, weak turbulence
#   aoctl run experiments/keck-2021-05-24-day-rlmmse.yaml target.h_mag=12  # faint star
defaults:
  - system: keck_pywfs
  - atmosphere: bench_single_layer      # from the paper: r0 = 16 cm, 15 m/s, one layer
  - controller_defaults: keck_nominal   # from the paper: k 0.99, g 0.4, LO 1, HO 0.4, CoF 5, 300 modes
  - _self_

name: keck-2021-05-24-day-rlmmse
description: >
  Mirrors Fig. 1 of van Kooten et al. 2021 (Sec. 4, May 24 2021): RMS wavefront error as
  measured by the PyWFS (controlled modes only) while the RLMMSE predictor is switched on
  and off, and the PDFs of predictor and integrator. From the paper: single-layer
  turbulence on the DM with r0 = 16 cm and 15 m/s (atmosphere bench_single_layer); the
  nominal Keck leaky integrator (k = 0.99, g = 0.4, LO gain 1, HO gain 0.4, CoF 5 lambda/D,
  Sec. 3.1) with 300 modes (Sec. 4 and Table 1); RLMMSE (Eqs. batch_LMMSE, auto_update,
  cross_update) run in the background on O(1000) frames before prediction is enabled
  and then updated continuously; the semi-open-loop law (Eq. open_loop). The paper reports
  a median RMS improvement of about 1.15x. Choices NOT in the paper (the paper gives no
  RLMMSE settings for this test): lag 2 (the paper's conclusion for the 1.7-frame delay),
  temporal order 2, alpha 1e6 nm^2 with the persistence prior (the settings of the
  project's smoke plan; a first try with order 5, alpha 1e4, zero prior and 1000 warm-up
  frames from scratch ran far worse than the integrator), forgetting 0.9999 per frame, exact block updates every
  64 frames, the recursion started from the batch solution on the integrator period just
  before (the paper's 'runs in the background'), the first 1000 frames after each switch
  dropped from the statistics, m = 0.5 and integrator
  gain 0.2 under the predictor (the EOF values of Figs. 2-3), a bench source of H = 5 (the
  bench light source is bright; its magnitude is not given), three on/off cycles of 20 s
  integrator + 20 s RLMMSE (the paper's Fig. 1 durations are not given in the text), and a
  final 20 s integrator period (compared with the first one: a null test of the spread).
  Shortening: the whole test is 140 s of simulated time; each RLMMSE period is compared
  with the 20 s integrator period just before it, so each ratio rests on ~20000 frames
  (the bootstrap interval in the summary shows the spread; --length-scale 0.1 leaves
  2 s per period and visibly wider intervals, and fewer RLMMSE frames after warm-up).
seed: 20210524
target: {name: bench-source, h_mag: 5.0}   # choice: the bench source's magnitude is not in the paper
record: {command_every: 10, map_every: 1000, rerun: true}

controller_defaults:
  rlmmse:
    kind: rlmmse
    lag: 2                 # choice (the paper's conclusion, Sec. 6)
    order: 2               # choice (as experiments/smoke/smoke-predictors.yaml)
    alpha: 1.0e+6          # choice [nm^2] (as the smoke plan)
    prior: persistence     # choice (aoctl addition): alpha pulls towards w_hat(t + 2) = w(t)
    forgetting: 0.9999     # choice: the recursion forgets over ~10 s
    block: 64              # choice: exact block Woodbury update every 64 frames
    warmup_frames: 0       # the background training is the integrator period before (train)
    train: previous_segment  # paper: runs in the background on O(1000)+ frames, then enabled
    m: 0.5                 # choice (Figs. 2-3 EOF value)
    gain: 0.2              # choice: integrator gain reduced to 0.2 under the predictor (Figs. 2-3)
    modes: 300             # paper
    background_gain: 0.4

datasets:
  - name: on-off
    duration_s: 140.0
    controllers:
      integrator: {gain: 0.4}
    schedule:
      - {at_s: 0.0,   controller: integrator, label: int-1}
      - {at_s: 20.0,  controller: rlmmse, drop_frames: 1000, label: rlmmse-1}   # warm-up dropped
      - {at_s: 40.0,  controller: integrator, compare_to: null, label: int-2}
      - {at_s: 60.0,  controller: rlmmse, drop_frames: 1000, label: rlmmse-2}
      - {at_s: 80.0,  controller: integrator, compare_to: null, label: int-3}
      - {at_s: 100.0, controller: rlmmse, drop_frames: 1000, label: rlmmse-3}
      - {at_s: 120.0, controller: integrator, compare_to: int-1, label: int-4}  # null test
