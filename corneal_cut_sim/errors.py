"""The package's error hierarchy: one root, one class per kind of failure a user can cause.

A leaf module (no imports), so every layer may derive from it; each class below the root lives
in the module that raises it (one small error class per module), the FE core's in
:mod:`corneal_cut_sim.fe.errors`. The command line (:func:`corneal_cut_sim.cli.main`) catches
:class:`CornealCutSimError` once: one line ``error: <message>`` on stderr, exit 2. Anything else
is a bug and keeps its traceback, exit 1. The node's ``main`` does the same at start-up; at run
time it counts a rejected pose and goes on.

    CornealCutSimError
      InputError             a bad value: CLI option, node parameter, scenario field
        ConfigError          a config file that cannot be read, or a bad key / value in it
          PaperTargetsError  config/paper_targets.yaml missing or malformed (paper)
        OutputPathError      an output path that cannot be written or already holds a run
        PoseRejected         a keratome pose refused by the node's gate (node_checks)
        FEInputError         invalid model input, raised by the FE core (fe.errors)
      InstabilityError       the explicit run went unstable (fe.errors)
      BagError, ReplayError  a bag that cannot be used; a replay's node failed (bags.errors)
      RecordingError         a rerun recording cannot be made or was not written (recording)
      CalibrationError       the fit lacks a feature to fit on (calibration)

Classes keep a builtin base where callers catch one: InputError is a ValueError,
InstabilityError, RecordingError and CalibrationError are RuntimeErrors.
"""


class CornealCutSimError(Exception):
    """Root of every error a user's input or environment can cause; str() says what and where."""


class InputError(CornealCutSimError, ValueError):
    """A bad input value; the message names the option, parameter or field."""


class ConfigError(InputError):
    """A config file that cannot be read or holds a bad key or value; names the file and key."""


class OutputPathError(InputError):
    """An output path that cannot be written, or that already holds an earlier run."""
