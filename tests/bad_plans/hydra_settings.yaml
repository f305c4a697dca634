# expect: hydra: Hydra's own settings are not part of a plan
defaults: [{atmosphere: bench_single_layer}, _self_]
hydra: {searchpath: ["file:///etc"]}
name: fine
target: {h_mag: 8}
datasets:
  - name: d
    duration_frames: 100
    controllers: {integrator: {}}
    schedule: [{at: 0, controller: integrator}]
