# expect: datasets.0.controllers.integrator._target_: plans are data
defaults: [{atmosphere: bench_single_layer}, _self_]
name: evil
target: {h_mag: 8}
datasets:
  - name: d
    duration_frames: 100
    controllers:
      integrator: {_target_: os.system, gain: 0.3}
    schedule: [{at: 0, controller: integrator}]
