# Fitted by `corneal-cut-sim calibrate --mesh realtime` on 2026-12-15, at 15 mmHg, 18 mmHg, 2 mm/s:
# failure_stress_pa (A) on the peaks the paper's cutting force and drop imply, rms 0.0384 N after 2 evaluations;
# cutting_stress_pa (sigma_c) on the paper's cutting (Q-R plateau) forces, rms 0.0344 N after 3 evaluations.
cutting_stress_pa: 3222412.2179137785
failure_stress_pa: 219441.30070723107
