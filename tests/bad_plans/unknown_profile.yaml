# expect: atmosphere: no config 'nope' in group 'atmosphere' (available: bench_single_layer, kaon303)
defaults: [{atmosphere: nope}, _self_]
name: fine
target: {h_mag: 8}
datasets:
  - name: d
    duration_frames: 100
    controllers: {integrator: {}}
    schedule: [{at: 0, controller: integrator}]
