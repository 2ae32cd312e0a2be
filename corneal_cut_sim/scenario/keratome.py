"""Rigid keratome (slit knife): a flat blade whose triangular tip reaches the full width at a
given distance from the tip (paper: 3.2 mm at 1.6 mm), as a convex polyhedron for the contact
kernel.

Blade frame: +x the insertion direction (the tip points along it), +y lateral (width), +z the
blade normal (thickness). A pose is the tip position (m) and the orientation of that frame as a
unit quaternion (x, y, z, w), the ROS convention of geometry_msgs/Pose.
"""
import functools
import math
from dataclasses import dataclass

import numpy as np
from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.solver import planes_to_world


@dataclass(frozen=True)
class Keratome:
    """Blade geometry, m. thickness_m is the blade's thickness; length_m is the blade length
    behind the point of full width. bevel_deg: half-angle of a symmetric bevel ground on the two
    cutting edges (each bevel face makes this angle with the mid-plane and meets the other at a
    sharp edge); 0 = a flat blade with a square front of the full thickness."""

    full_width_m: float = 3.2e-3
    full_width_at_m: float = 1.6e-3
    thickness_m: float = 0.15e-3
    length_m: float = 4.0e-3
    bevel_deg: float = 0.0

    def __post_init__(self):
        for name in ("full_width_m", "full_width_at_m", "thickness_m", "length_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise FEInputError(f"keratome {name} must be a positive number, got {v!r}")
        b = self.bevel_deg
        if not (isinstance(b, (int, float)) and 0.0 <= b < 90.0):
            raise FEInputError(f"keratome bevel_deg must lie in [0, 90), got {b!r}")

    @property
    def cutting_planes(self):
        """Indices in local_planes() of the planes that cut: the two edges, or their four bevel
        faces."""
        return (2, 3) if self.bevel_deg == 0.0 else (2, 3, 7, 8)

    def width_at(self, insertion_m):
        """Blade width (m) at a distance behind the tip (m): the width of the cut so far."""
        s = np.clip(np.asarray(insertion_m, float), 0.0, None)
        return np.minimum(s / self.full_width_at_m, 1.0) * self.full_width_m

    def local_planes(self):
        """(points (k, 3), outward normals (k, 3)) of the blade in its own frame: k = 7 for a
        flat blade, 9 with a bevel (the edge planes tilted to +z, plus two tilted to -z)."""
        pts, nrm = _local_planes(self)
        return pts.copy(), nrm.copy()

    def _planes(self):
        half_w, L = 0.5 * self.full_width_m, self.full_width_at_m
        half_t, back = 0.5 * self.thickness_m, -(self.full_width_at_m + self.length_m)
        e = np.hypot(half_w, L)
        pts = np.array([[0, 0, half_t], [0, 0, -half_t],          # faces
                        [0, 0, 0], [0, 0, 0],                      # cutting edges through the tip
                        [-L, half_w, 0], [-L, -half_w, 0],         # lateral sides
                        [back, 0, 0]], dtype=float)                # back
        nrm = np.array([[0, 0, 1], [0, 0, -1],
                        [half_w / e, L / e, 0], [half_w / e, -L / e, 0],
                        [0, 1, 0], [0, -1, 0],
                        [-1, 0, 0]], dtype=float)
        if self.bevel_deg > 0.0:  # bevel faces through the edges, tilted by the bevel angle
            sb, cb = np.sin(np.radians(self.bevel_deg)), np.cos(np.radians(self.bevel_deg))
            bev = [sb * nrm[2] + [0, 0, cb], sb * nrm[3] + [0, 0, cb],
                   sb * nrm[2] - [0, 0, cb], sb * nrm[3] - [0, 0, cb]]
            nrm = np.vstack([nrm[:2], bev[:2], nrm[4:], bev[2:]])
            pts = np.vstack([pts, [[0, 0, 0], [0, 0, 0]]])
        return pts, nrm

    def world_planes(self, tip_position, rotation):
        """Planes in the world: tip (3,) m and rotation matrix (3, 3) of the blade frame."""
        pts, nrm = _local_planes(self)
        return planes_to_world(pts, nrm, np.asarray(tip_position, float),
                               np.asarray(rotation, float))

    def contains(self, points, tip_position, rotation, margin=0.0):
        """Boolean (n,): points (n, 3) m inside the blade, or, with margin (m) > 0, inside the
        blade grown by the margin (every point within the margin of the blade is)."""
        p, n = self.world_planes(tip_position, rotation)
        g = np.einsum("kj,nj->nk", n, np.asarray(points, float)) - np.einsum("kj,kj->k", n, p)
        return np.all(g < margin, axis=1)


@functools.lru_cache(maxsize=8)
def _local_planes(keratome):
    """The blade's local planes, built once per geometry (the keratome is frozen and
    hashable; world_planes runs at every pose), read-only."""
    pts, nrm = keratome._planes()
    pts.setflags(write=False)
    nrm.setflags(write=False)
    return pts, nrm


def quaternion_to_matrix(q, tol=1e-6):
    """Rotation matrix (3, 3) of a unit quaternion (x, y, z, w). Raises FEInputError if it is not
    unit within tol or not finite."""
    q = np.asarray(q, float)
    if q.shape != (4,):
        raise FEInputError(f"quaternion must be 4 finite numbers (x, y, z, w), got {q!r}")
    x, y, z, w = q.tolist()  # floats: scalar math, a pose at 1 kHz
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm):
        raise FEInputError(f"quaternion must be 4 finite numbers (x, y, z, w), got {q!r}")
    if abs(norm - 1.0) > tol:
        raise FEInputError(f"quaternion is not unit: |q| = {norm:.6g}")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
