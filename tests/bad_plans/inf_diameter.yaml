# expect: system.diameter_m: must be a finite number (got inf)
defaults: [{system: keck_pywfs}, {atmosphere: bench_single_layer}, _self_]
name: fine
system: {diameter_m: .inf}
target: {h_mag: 8}
datasets:
  - name: d
    duration_frames: 100
    controllers: {integrator: {}}
    schedule: [{at: 0, controller: integrator}]
