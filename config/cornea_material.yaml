# Corneal material of the FE core, SI units. Loaded by corneal_cut_sim.config.load_material.
# Each value says where it comes from.
a_pa: 0.22e+6            # paper Eq. 1 (Band Band et al. 2021, from Elsheikh et al. 2011)
b: 32.88                 # paper Eq. 1
equivalent_strain: paper # paper Eq. 3 as printed (factor 2/3); 'von_mises' for sqrt(2)/3
poisson: 0.49            # literature: cornea modelled nearly incompressible (0.45-0.49 common)
density_kg_m3: 1062.0    # literature: corneal tissue density ~1.06 g/cm^3
failure_stress_pa: .inf  # paper Eq. 4 A; .inf here: the scenario takes the value fitted by `calibrate` (config/calibration.yaml)
cutting_release_spacings: 4.0  # chosen: the edge traction's release (after sigma_c), in embedded-point spacings; 1 gave 0.06-0.07 N stick-slip jumps at 200 Hz, 3: 0.017 N, 6: 0.011 N (90 deg, 2 mm/s, 15 mmHg)
