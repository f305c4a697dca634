# expect: atmosphere: layer cn2_fraction values must sum to 1
name: fine
atmosphere:
  r0_m: 0.16
  layers:
    - {altitude_m: 0, cn2_fraction: 0.5, wind_speed_ms: 10}
    - {altitude_m: 5000, cn2_fraction: 0.3, wind_speed_ms: 20}
target: {h_mag: 8}
datasets:
  - name: d
    duration_frames: 100
    controllers: {integrator: {}}
    schedule: [{at: 0, controller: integrator}]
