"""The workflow's error: input it cannot analyse (a bad run, a condition outside the model)."""
from corneal_cut_sim.errors import InputError


class DiscrepancyInputError(InputError):
    """Measured runs the discrepancy workflow cannot use; the message names the run."""
