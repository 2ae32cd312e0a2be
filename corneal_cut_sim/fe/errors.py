"""Errors raised by the FE core. Each message names the offending input."""


class FEInputError(ValueError):
    """Invalid model input: mesh, material constant, boundary condition or time step."""


class InstabilityError(RuntimeError):
    """The explicit run went unstable (non-finite energy or an inverted element)."""
