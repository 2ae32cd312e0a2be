# Fitted by `corneal-cut-sim calibrate --mesh realtime` on 2026-12-15 (2 mm/s; 15, 18 mmHg).
failure_stress_pa: 219441.30070723107  # A: on the peaks the paper's cutting force and drop imply, rms 0.0384 N
cutting_stress_pa: 3222412.2179137785  # sigma_c: on the paper's Q-R cutting forces, rms 0.0344 N
