# expect: duplicate_key.yaml:10:1: malformed YAML: key 'name' appears twice
defaults: [{atmosphere: bench_single_layer}, _self_]
name: first
target: {h_mag: 8}
datasets:
  - name: d
    duration_frames: 100
    controllers: {integrator: {}}
    schedule: [{at: 0, controller: integrator}]
name: second
