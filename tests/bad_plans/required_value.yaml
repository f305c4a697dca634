# expect: target.h_mag: required, but the plan leaves it as ???
defaults: [{atmosphere: bench_single_layer}, _self_]
name: fine
target:
  h_mag: ???
datasets:
  - name: d
    duration_frames: 100
    controllers: {integrator: {}}
    schedule: [{at: 0, controller: integrator}]
