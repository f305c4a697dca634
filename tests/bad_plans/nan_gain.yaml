# expect: datasets.0.controllers.integrator.gain: must be a finite number (got nan)
defaults: [{atmosphere: bench_single_layer}, _self_]
name: fine
target: {h_mag: 8}
datasets:
  - name: d
    duration_frames: 100
    controllers: {integrator: {gain: .nan}}
    schedule: [{at: 0, controller: integrator}]
