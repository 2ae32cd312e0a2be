# Fitted by `corneal-cut-sim calibrate --mesh realtime` on 2026-12-15: the paper's 2 mm/s
# cutting (Q-R plateau) forces at 15 mmHg, 18 mmHg; rms plateau error 0.0354 N after 3 evaluations.
cutting_stress_pa: 838020.51813595
