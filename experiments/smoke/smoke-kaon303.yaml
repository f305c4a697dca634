# Smoke test (CI): two datasets of 1 s each on the KAON 303 seven-layer Mauna Kea profile,
# exercising a fractional switch (at), a switch in seconds (at_s) and night_time_s.
defaults:
  - system: keck_pywfs
  - atmosphere: kaon303
  - controller_defaults: keck_nominal
  - _self_

name: smoke-kaon303
description: Two short datasets with integrator gain switches on the KAON 303 profile.
seed: 2
target: {name: smoke-star, h_mag: 8.0}
record: {command_every: 10, map_every: 100, rerun: true}

datasets:
  - name: g04-to-g03
    duration_frames: 1000
    controllers:
      integrator: {gain: 0.4}
      integrator-g03: {kind: integrator, gain: 0.3}
    schedule:
      - {at: 0.0, controller: integrator}
      - {at: 0.5, controller: integrator-g03, drop_frames: 50}
  - name: g03-to-g04
    duration_s: 1.0
    night_time_s: 60.0
    controllers:
      integrator: {gain: 0.3}
      integrator-g04: {kind: integrator, gain: 0.4}
    schedule:
      - {at_s: 0.0, controller: integrator}
      - {at_s: 0.5, controller: integrator-g04, drop_frames: 50}
