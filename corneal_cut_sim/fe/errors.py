"""Errors raised by the FE core. Each message names the offending input.

Both sit below the package's root :class:`~corneal_cut_sim.errors.CornealCutSimError` (a leaf
module without imports, so the core still depends on nothing above it) and keep their builtin
bases, so ``except ValueError`` / ``except RuntimeError`` still catch them."""
from corneal_cut_sim.errors import CornealCutSimError, InputError


class FEInputError(InputError):
    """Invalid model input: mesh, material constant, boundary condition or time step (a
    ValueError)."""


class InstabilityError(CornealCutSimError, RuntimeError):
    """The explicit run went unstable (non-finite energy or an inverted element)."""
