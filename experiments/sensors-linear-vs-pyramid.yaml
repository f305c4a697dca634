# One plan for both wavefront sensors (issue 7): does the predictor's gain over the
# integrator hold with a diffractive pyramid? Run it twice and compare:
#
#   aoctl run experiments/sensors-linear-vs-pyramid.yaml --out runs
#   aoctl run experiments/sensors-linear-vs-pyramid.yaml --out runs system.wfs.model=pyramid
#   aoctl run experiments/sensors-linear-vs-pyramid.yaml --out runs system.wfs.model=pyramid \
#       system.wfs.optical_gains.compensate=true
#   aoctl compare runs/<linear> runs/<pyramid>
#
# KAON 303 (r0 16 cm at 500 nm, seven layers), a star of H = 8, two datasets of 20 s, each
# an integrator for 12 s and then the EOF predictor (Eq. EOF: lag 2, order 5, alpha 1)
# trained on the integrator period, for 8 s; K-band vortex exposures of 1 s:
#   nominal:  the paper's integrator (keck_nominal: g 0.4, leak 0.99, LO 1 / HO 0.4 at CoF
#             5 lambda/D, 300 modes), EOF with m 0.5, g 0.2;
#   low-gain: Table 1's dataset 0 (integrator g 0.15, HO gain 0, CoF 3; EOF m 0.56) with
#             order 5 instead of 10 (12 s of training is short for order 10).
# With the pyramid, optical gains are probed every 500 frames (the loop never sees the
# probes) and, in the third run, compensated in the command matrix. docs/physics.md
# (section 3b) has the results.
defaults:
  - system: keck_pywfs
  - atmosphere: kaon303
  - controller_defaults: keck_nominal
  - _self_

name: sensors-linear-vs-pyramid
description: Integrator then EOF on KAON 303 at H = 8; run with wfs.model linear and pyramid.
seed: 7
system:
  wfs:
    optical_gains: {every: 0}
target: {name: star-h8, h_mag: 8.0}
record: {command_every: 20, map_every: 2000, rerun: true}
science: {enabled: true, band: K, exposure_s: 0.1, coadds: 10}

datasets:
  - name: nominal
    duration_s: 20.0
    controllers:
      integrator: {}
      eof:
        kind: eof
        lag: 2
        order: 5
        alpha: 1.0
        m: 0.5
        gain: 0.2
        modes: 300
        train: previous_segment
    schedule:
      - {at_s: 0.0, controller: integrator, label: integrator}
      - {at_s: 12.0, controller: eof, drop_frames: 1000, label: eof}
  - name: low-gain
    duration_s: 20.0
    controllers:
      integrator: {gain: 0.15, ho_gain: 0.0, cof_lod: 3.0}
      eof:
        kind: eof
        lag: 2
        order: 5
        alpha: 1.0
        m: 0.56
        gain: 0.15
        ho_gain: 0.0
        cof_lod: 3.0
        modes: 300
        train: previous_segment
    schedule:
      - {at_s: 0.0, controller: integrator, label: integrator}
      - {at_s: 12.0, controller: eof, drop_frames: 1000, label: eof}
