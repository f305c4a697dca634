# The on-sky target of the night of July 27 2021 (van Kooten et al. 2021, Sec. 5.2): H = 6.1.
name: HIP 117578
h_mag: 6.1
