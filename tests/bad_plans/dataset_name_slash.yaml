# expect: datasets.0.name: must be 1-64 letters
defaults: [{atmosphere: bench_single_layer}, _self_]
name: fine
target: {h_mag: 8}
datasets:
  - name: ../../etc
    duration_frames: 100
    controllers: {integrator: {}}
    schedule: [{at: 0, controller: integrator}]
