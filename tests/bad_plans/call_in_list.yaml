# expect: datasets.0.schedule.0._call_: plans are data
defaults: [{atmosphere: bench_single_layer}, _self_]
name: evil
target: {h_mag: 8}
datasets:
  - name: d
    duration_frames: 100
    controllers: {integrator: {}}
    schedule: [{at: 0, controller: integrator, _call_: true}]
