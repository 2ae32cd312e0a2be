# Fitted by `corneal-cut-sim calibrate --mesh realtime` on 2026-12-15, at 15 mmHg, 18 mmHg, 2 mm/s:
# failure_stress_pa (A) on the peaks the paper's cutting force and drop imply, rms 0.0384 N after 4 evaluations;
# cutting_stress_pa (sigma_c) on the paper's cutting (Q-R plateau) forces, rms 0.0345 N after 3 evaluations.
# cutting_stress_pa converted by hand to the work-per-volume law (3 x the fitted 691456 Pa edge
# traction with its 6-spacing release: the same cohesive law on the realtime mesh).
cutting_stress_pa: 2074368.06
failure_stress_pa: 319933.9340810524
