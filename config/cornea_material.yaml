# Corneal material of the FE core, SI units. Loaded by corneal_cut_sim.config.load_material.
# Each value says where it comes from.
a_pa: 0.22e+6            # paper Eq. 1 (Band Band et al. 2021, from Elsheikh et al. 2011)
b: 32.88                 # paper Eq. 1
equivalent_strain: paper # paper Eq. 3 as printed (factor 2/3); 'von_mises' for sqrt(2)/3
poisson: 0.49            # literature: cornea modelled nearly incompressible (0.45-0.49 common)
density_kg_m3: 1062.0    # literature: corneal tissue density ~1.06 g/cm^3
failure_stress_pa: .inf  # paper Eq. 4 A; .inf here: the scenario takes the value fitted by `calibrate` (config/calibration.yaml)
cutting_rise_m: 1.0e-4  # chosen (numerical): the edge's penetration over which a point's traction rises to its peak (m); measured largest 200 Hz jump Q..full width (90 deg, 2 mm/s, 15 mmHg, realtime): 0 (at the contact stiffness, peak after 0.1 um) -> 0.0235 N, 0.1 mm -> 0.008 N, 0.3 mm -> 0.006 N
cutting_release_m: 1.0e-3  # chosen (numerical): the edge cut's process zone (m); measured largest 200 Hz jump Q..full width (90 deg, 2 mm/s, 15 mmHg, realtime, no rise): 0.65 mm -> 0.021 N, 1.0 mm -> 0.013-0.0235 N (A 0.32 / 0.22 MPa) (earlier law, release in realtime spacings of 0.108 mm: 1 -> 0.06-0.07 N stick-slip, 3 -> 0.017 N, 4 -> 0.024 N, 6 -> 0.016 N)
puncture_length_m: 3.0e-3  # chosen (numerical): radius of the nonlocal stress average for the puncture (A); peak realtime / refined mesh at equal A by radius: 0 -> 2.4-2.6x, 1 mm -> 1.27-1.29x, 2 mm -> 1.07-1.09x, 3 mm -> 1.03x (A = 0.23-0.45 MPa, 2 mm/s, 15 mmHg, no cutting)
