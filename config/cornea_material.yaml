# Corneal material of the scenario, SI units: the layer over the library defaults
# (corneal_cut_sim.config). A value left null is set by a layer above it.
a_pa: 0.22e+6              # paper Eq. 1 (Band Band et al. 2021, from Elsheikh et al. 2011)
b: 32.88                   # paper Eq. 1
equivalent_strain: paper   # paper Eq. 3 as printed (factor 2/3); 'von_mises' for sqrt(2)/3
poisson: 0.49              # literature: cornea nearly incompressible (0.45-0.49 common)
density_kg_m3: 1062.0      # literature: corneal tissue density ~1.06 g/cm^3
failure_stress_pa: null    # paper Eq. 4 A: fitted by `calibrate`, in config/calibration.yaml
cutting_stress_pa: null    # edge resistance sigma_c (J/m^3): fitted by `calibrate`, in config/calibration.yaml
cutting_rise_m: 1.0e-4     # numerical choice: smallest rise without single-sample jumps at 200 Hz (docs/model.md)
cutting_release_m: 1.0e-3  # numerical choice: the edge cut's process zone (docs/model.md)
puncture_length_m: 3.0e-3  # numerical choice: nonlocal radius giving a mesh-independent peak (docs/model.md)
