# Corneal material of the scenario, SI units: the layer over the library defaults
# (corneal_cut_sim.config). A value left null is set by a layer above it.
a_pa: 0.22e+6              # paper Eq. 1 (Band Band et al. 2021, from Elsheikh et al. 2011)
b: 32.88                   # paper Eq. 1
equivalent_strain: paper   # paper Eq. 3 as printed (factor 2/3); 'von_mises' for sqrt(2)/3
poisson: 0.49              # literature: cornea nearly incompressible (0.45-0.49 common)
density_kg_m3: 1062.0      # literature: corneal tissue density ~1.06 g/cm^3
failure_stress_pa: 6.7e+7  # paper Eq. 4 A, the posterior layer's stress F_L / t_L^2 at its puncture (A t_L^2 = 0.06 N): an estimate, overridden by the fitted A in config/calibration.yaml
cutting_toughness_j_m2: 150.0  # G_c: the paper's 0.211 N plateau / (t dw/dx) = 0.211 / (0.69 mm x 2) ~ 150 J/m^2: an estimate, overridden by the fitted G_c in config/calibration.yaml
cut_spacing_m: 3.0e-5      # numerical choice: cut points well inside the process zone (docs/model.md)
cut_rise_m: 3.0e-5         # numerical choice: rise of a point's edge traction (docs/model.md)
cut_release_m: 1.0e-4      # numerical choice: the edge cut's process zone (docs/model.md)
puncture_layer_m: 3.0e-5   # PROVISIONAL posterior layer (Descemet's membrane and endothelium) cut after its puncture (docs/model.md)
