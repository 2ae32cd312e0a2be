# Fitted by `corneal-cut-sim calibrate --mesh realtime` on 2026-12-23, 2 mm/s at 15 and 18 mmHg: G_c on the paper's cutting forces 0.211 / 0.281 N, then A on its drop 0.123 (the mean over the two IOPs) and peak ratio 1.24 (corneal_cut_sim/calibration.py).
cutting_toughness_j_m2: 148.40725511358158  # G_c at P0; cutting force rms error 0.0000 N
failure_stress_pa: 71557619.24179353  # A at P0; peak rms error 0.0015 N
# The fitted IOP law, empirical (the model's own IOP effect is far smaller, docs/model.md): G_c and A x (P / P0)^k; exponents 0 (validate --physical-only) switch it off.
iop_reference_pa: 1999.835811225  # P0 = 15 mmHg
iop_exponent_toughness: 1.6004211912119382  # k_G
iop_exponent_strength: -1.7019016302952887  # k_A
