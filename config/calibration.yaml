# A and G_c fitted by `corneal-cut-sim calibrate` go here.
