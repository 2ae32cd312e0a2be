# A and G_c fitted by `corneal-cut-sim calibrate` go here (none yet for the cut law per unit area).
