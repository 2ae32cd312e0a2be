"""Errors of the bags package: one for bags, one for the node of a replay (both below the
package's root :class:`~corneal_cut_sim.errors.CornealCutSimError`)."""
from corneal_cut_sim.errors import CornealCutSimError


class BagError(CornealCutSimError):
    """A bag that cannot be written, read or replayed; the message names the bag and the problem."""


class ReplayError(CornealCutSimError):
    """The node of a replay did not start, died, or stopped answering; the message says which,
    and where its log is."""
