# The Keck II PyWFS leaky integrator as normally run (van Kooten et al. 2021, Sec. 2,
# Eq. leaky_int): leak k = 0.99, gain g = 0.4, LO gain 1 and HO gain 0.4 split at the
# cut-off frequency CoF = 5 lambda/D (the modulation radius); 300 controlled modes (Sec. 4).
integrator:
  kind: integrator
  gain: 0.4
  leak: 0.99
  lo_gain: 1.0
  ho_gain: 0.4
  cof_lod: 5.0
  modes: 300
