# Mauna Kea seven-layer turbulence profile of Keck Adaptive Optics Note 303
# (C. Neyman, "KAON 303: Atmospheric parameters for Mauna Kea", W. M. Keck Observatory,
# December 2004), the profile the paper plays on the Keck II bench (van Kooten et al.
# 2021, Sec. 4: daytime tests of July 27 2021).
profile: kaon303
r0_m: 0.16                  # at 500 nm, zenith (0.63" seeing): the r0 of the paper's bench tests, our choice
L0_m: 30.0                  # outer scale: a typical Mauna Kea value, our choice (not from KAON 303)
zenith_deg: 0.0
# Altitudes, Cn2 fractions and wind speeds are KAON 303's. Wind directions are NOT tabulated
# there; our choice: the ground layer blows towards 0 deg, the 2.1 and 4.1 km layers turn to
# 20 and 40 deg, and the four upper layers, which KAON 303 gives the same 29 m/s, share one
# direction (60 deg) as layers carried by the same jet stream. Layers with the same wind
# vector add up to one frozen-flow screen (exact on axis), so the simulator runs 4 screens.
layers:
  - {altitude_m: 0,     cn2_fraction: 0.369, wind_speed_ms: 6.7,  wind_direction_deg: 0}
  - {altitude_m: 2100,  cn2_fraction: 0.219, wind_speed_ms: 13.9, wind_direction_deg: 20}
  - {altitude_m: 4100,  cn2_fraction: 0.127, wind_speed_ms: 20.8, wind_direction_deg: 40}
  - {altitude_m: 6500,  cn2_fraction: 0.101, wind_speed_ms: 29.0, wind_direction_deg: 60}
  - {altitude_m: 9000,  cn2_fraction: 0.046, wind_speed_ms: 29.0, wind_direction_deg: 60}
  - {altitude_m: 12000, cn2_fraction: 0.111, wind_speed_ms: 29.0, wind_direction_deg: 60}
  - {altitude_m: 14800, cn2_fraction: 0.027, wind_speed_ms: 29.0, wind_direction_deg: 60}
