# The daytime bench turbulence of van Kooten et al. 2021 (Sec. 4, Fig. 1, RLMMSE test of
# May 24 2021): a single layer with r0 = 16 cm and 15 m/s, played on the DM.
profile: bench_single_layer
r0_m: 0.16                  # at 500 nm (paper Sec. 4, Fig. 1)
L0_m: 30.0                  # not given in the paper; the same choice as kaon303
zenith_deg: 0.0
layers:
  - {altitude_m: 0, cn2_fraction: 1.0, wind_speed_ms: 15.0, wind_direction_deg: 0}
