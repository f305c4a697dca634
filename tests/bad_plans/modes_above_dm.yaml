# expect: datasets.0.controllers.integrator.modes: more modes than the DM controls (at most
defaults: [{system: keck_pywfs}, {atmosphere: bench_single_layer}, _self_]
name: fine
target: {h_mag: 8}
datasets:
  - name: d
    duration_frames: 100
    controllers: {integrator: {modes: 5000}}
    schedule: [{at: 0, controller: integrator}]
