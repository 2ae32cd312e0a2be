"""The one place where non-SI units at the CLI/config edge become SI."""

PA_PER_MMHG = 133.322387415  # conventional millimetre of mercury
M_PER_MM = 1e-3


def mmhg_to_pa(p_mmhg):
    """Pressure in mmHg -> Pa."""
    return float(p_mmhg) * PA_PER_MMHG


def mm_to_m(x_mm):
    """Length in mm -> m."""
    return float(x_mm) * M_PER_MM


def m_to_mm(x_m):
    """Length in m -> mm (for help texts and labels)."""
    return float(x_m) / M_PER_MM


def mm_s_to_m_s(v_mm_s):
    """Speed in mm/s -> m/s."""
    return float(v_mm_s) * M_PER_MM


def pa_to_mmhg(p_pa):
    """Pressure in Pa -> mmHg (for labels and reports)."""
    return float(p_pa) / PA_PER_MMHG


def condition_label(velocity_m_s, iop_pa):
    """File-name label of a (speed m/s, IOP Pa) condition: '2mm_s_15mmHg'."""
    return f"{velocity_m_s / M_PER_MM:g}mm_s_{pa_to_mmhg(iop_pa):g}mmHg"


def m_s_to_mm_s(v_m_s):
    """Speed in m/s -> mm/s (for node parameters and labels)."""
    return float(v_m_s) / M_PER_MM
