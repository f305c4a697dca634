# On-sky night of June 20 2021 (van Kooten et al. 2021, Sec. 5.1, Figs. 4 and 5):
# TIC 125676063 (H = 4.24), non-coronagraphic, EOF prediction with lag 1 and with lag 2
# and the m / g adjustments made during the prediction periods.
#
#   aoctl run experiments/keck-2021-06-20-night.yaml --out runs
#   aoctl run experiments/keck-2021-06-20-night.yaml --length-scale 0.1   # rehearsal
#   # lag 2 with the (m, g) = (0.6, 0.15) that makes lag 1 diverge (docs/reproduction.md):
#   aoctl run experiments/keck-2021-06-20-night.yaml datasets.1.controllers.eof-b.m=0.6 \
#       datasets.1.controllers.eof-b.gain=0.15
defaults:
  - system: keck_pywfs
  - atmosphere: kaon303                 # choice: the paper gives no profile for this night
  - controller_defaults: keck_nominal   # from the paper: k 0.99, g 0.4, LO 1, HO 0.4, CoF 5
  - _self_

name: keck-2021-06-20-night
description: >
  Mirrors Figs. 4 (RMS time series with prediction periods) and 5 (RMS PDFs, lag 1 and
  lag 2) of van Kooten et al. 2021 (Sec. 5.1, June 20 2021). From the paper: target
  TIC 125676063 with H = 4.24; non-coronagraphic imaging (aoctl's science camera models
  only the vortex coronagraph, so no NIRC2 images and no Strehl series are simulated:
  science is off, and Fig. 4's bottom panel is not reproduced); EOF prediction with
  alpha = 1 trained on 1 minute of telemetry (l = 60000, Sec. 3.2); the mixing factor m
  and the integrator gain g adjusted during each prediction period; a lag of 1 and a lag
  of 2 in the POL step; integrator data before and after prediction; the nominal
  integrator (k = 0.99, g = 0.4, LO gain 1, HO gain 0.4, CoF 5, Sec. 3.1) with 300 modes.
  The paper finds that lag 1 improves the RMS but leaves a tail of large RMS values in the
  PDF, that lag 2 removes the tail, and that lag 2 gives a 1.7x RMS improvement (against
  an integrator degraded by secondary-mirror problems and an old command matrix, which
  aoctl does not model). Choices NOT in the paper: KAON 303 turbulence at 0.63" seeing
  (r0 = 16 cm; no seeing is given for this night); order 10; the adjustments (m, g) =
  (0.5, 0.2) then (0.4, 0.25) (the paper gives no values; a first choice of (0.6, 0.15)
  made the lag-1 loop diverge within a second, which aborts the run, so the adjustment
  lowers m instead); 60 s of integrator before each
  predictor, so per lag: 60 s integrator, 30 s prediction (m, g) = (0.5, 0.2), 60 s
  integrator, 30 s prediction (0.4, 0.25), 30 s integrator (compared with the first
  integrator period: a null test). Each prediction period trains on the integrator
  period just before it (choice: clean training data), so the (m, g) adjustment here is
  a retrained filter with new m, g rather than the paper's on-the-fly change of m and g.
  Shortening: the paper's quarter night is ~2 h; here each
  lag gets 210 s of simulated time, so each ratio rests on ~29500 frames against 60000
  (the bootstrap intervals show the spread); --length-scale shortens the training with
  the periods.
seed: 20210620
target: {name: TIC 125676063, h_mag: 4.24}   # paper
science: {enabled: false}                    # paper: non-coronagraphic images (not modelled)

controller_defaults:
  eof:
    kind: eof
    alpha: 1.0               # paper
    order: 10                # choice (the RTC's usual order, Sec. 3.2)
    train: previous_segment
    train_frames: 60000      # paper: 1 minute of telemetry (l = 60000)
    modes: 300

datasets:
  - name: lag1
    duration_s: 210.0
    controllers:
      integrator: {gain: 0.4}
      eof-a: {kind: eof, lag: 1, m: 0.5, gain: 0.2}     # paper: lag 1; m, g: choice
      eof-b: {kind: eof, lag: 1, m: 0.4, gain: 0.25}    # the adjustment: choice
    schedule:
      - {at_s: 0.0,   controller: integrator, label: int-before}
      - {at_s: 60.0,  controller: eof-a, drop_frames: 500, label: lag1-a}
      - {at_s: 90.0,  controller: integrator, drop_frames: 500, compare_to: null, label: int-mid}
      - {at_s: 150.0, controller: eof-b, drop_frames: 500, label: lag1-b}
      - {at_s: 180.0, controller: integrator, drop_frames: 500, compare_to: int-before, label: int-after}
  - name: lag2
    duration_s: 210.0
    controllers:
      integrator: {gain: 0.4}
      eof-a: {kind: eof, lag: 2, m: 0.5, gain: 0.2}     # paper: lag 2
      eof-b: {kind: eof, lag: 2, m: 0.4, gain: 0.25}
    schedule:
      - {at_s: 0.0,   controller: integrator, label: int-before}
      - {at_s: 60.0,  controller: eof-a, drop_frames: 500, label: lag2-a}
      - {at_s: 90.0,  controller: integrator, drop_frames: 500, compare_to: null, label: int-mid}
      - {at_s: 150.0, controller: eof-b, drop_frames: 500, label: lag2-b}
      - {at_s: 180.0, controller: integrator, drop_frames: 500, compare_to: int-before, label: int-after}
