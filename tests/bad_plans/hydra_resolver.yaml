# expect: description: only plain references
defaults: [{atmosphere: bench_single_layer}, _self_]
name: leak
description: "run in ${hydra:runtime.cwd}"
target: {h_mag: 8}
datasets:
  - name: d
    duration_frames: 100
    controllers: {integrator: {}}
    schedule: [{at: 0, controller: integrator}]
