"""Small builders shared by the FE tests."""
import numpy as np

from corneal_cut_sim.fe.mesh import box_mesh


def distorted_box(n=3, size=1e-3, amp=0.15, seed=0):
    """Box mesh of n^3 elements with interior nodes moved randomly by amp * h (still valid)."""
    mesh = box_mesh(n, n, n, (size, size, size))
    rng = np.random.default_rng(seed)
    h = size / n
    interior = np.all((mesh.nodes > 1e-12) & (mesh.nodes < size - 1e-12), axis=1)
    mesh.nodes[interior] += amp * h * rng.uniform(-1, 1, (interior.sum(), 3))
    return mesh, interior


def ramp(t1):
    """Amplitude table rising linearly from 0 at t=0 to 1 at t1 (s)."""
    return (np.array([0.0, t1]), np.array([0.0, 1.0]))
