"""The discrepancy workflow: where simulation and measurement disagree, which missing effect of
a catalog explains it, fitted and checked on held-out data (``corneal-cut-sim discrepancy``).

inputs (measured runs at the edge), catalog (the candidate effects and base parameters),
residuals (simulated predictions on the measured samples, phases), screen (refit, score,
accept), report (the output folder)."""
