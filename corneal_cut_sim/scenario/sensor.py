"""The load cell's own dynamics: a first-order sensor, tau dy/dt = u - y.

A switchable part of the sensor model (InsertionConfig.load_cell_tau_s; 0 = an ideal sensor):
the insertion's samples are what the tissue exerts on the blade, averaged over each sample
interval; the recorded trace is their response through the sensor.
"""
import math

import numpy as np


def first_order_lag(time_s, values, tau_s):
    """Response (n, ...) of a first-order sensor with time constant tau_s (s) to samples
    `values` (n, ...) at times time_s (n,) s. Each sample is the input held over the interval
    that ends at it (the mean over the interval, as the session reports it), so the update is
    exact: y_k = a y_{k-1} + (1 - a) u_k, a = exp(-(t_k - t_{k-1}) / tau); y_0 = u_0 (at
    rest). tau_s = 0 returns the input."""
    u = np.asarray(values, dtype=float)
    if tau_s == 0.0 or len(u) == 0:
        return u.copy()
    if not (math.isfinite(tau_s) and tau_s > 0):
        raise ValueError(f"load cell time constant must be >= 0 s, got {tau_s!r}")
    a = np.exp(-np.diff(np.asarray(time_s, dtype=float)) / tau_s)
    y = np.empty_like(u)
    y[0] = u[0]
    for k in range(1, len(u)):
        y[k] = a[k - 1] * y[k - 1] + (1.0 - a[k - 1]) * u[k]
    return y


def sensed(trace, tau_s):
    """The trace as a first-order load cell with time constant tau_s (s) records it: force,
    torque and axial force through :func:`first_order_lag`; the other columns as they are."""
    if tau_s == 0.0:
        return trace
    from dataclasses import replace
    t = trace.time_s
    return replace(trace, force_n=first_order_lag(t, trace.force_n, tau_s),
                   torque_nm=first_order_lag(t, trace.torque_nm, tau_s),
                   axial_force_n=first_order_lag(t, trace.axial_force_n, tau_s))
