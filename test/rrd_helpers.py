"""Read-back checks shared by the rerun recording tests (recordings read with read_rrd)."""
import numpy as np

#: what every simulate / validate recording holds (a replay has force/measured, residual too)
RUN_ENTITIES = ("eye/surface", "eye/cut", "eye/blade", "eye/iop", "legend/stress_scale",
                "force/simulated", "wrench/force", "wrench/torque",
                "energy/kinetic_over_internal", "cut/deleted_elements")


def assert_entities(rrd, entities):
    """Every entity path in entities is in the read-back recording."""
    for ent in entities:
        assert ent in rrd, ent


def assert_force_matches_trace(rrd, trace, force_atol):
    """``force/simulated`` has one sample per sample of the run's Trace, at strictly increasing
    times equal to its time_s, with its axial force (rtol 1e-6, atol force_atol N)."""
    f = rrd["force/simulated"]
    assert len(f["sim_time_s"]) == len(trace)
    assert np.all(np.diff(f["sim_time_s"]) > 0)
    np.testing.assert_allclose(f["sim_time_s"], trace.time_s, atol=1e-9)
    np.testing.assert_allclose(np.concatenate(f["Scalars:scalars"]), trace.axial_force_n, rtol=1e-6,
                               atol=force_atol)
