"""numpy -> visualization_msgs/MarkerArray for the cutting node.

Three TRIANGLE_LIST markers in the node's frame, each with a fixed namespace and id 0:

- ``cornea_surface``: the deformed anterior surface, per-vertex colour by the nodal von Mises
  stress on the fixed scale of :func:`stress_colors`;
- ``cornea_cut``: the faces of the cut elements (deleted or partly cut), orange;
- ``keratome``: the blade, grey.

A reset publishes one DELETEALL marker first (:func:`delete_all`).
"""
import math

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from corneal_cut_sim.colour_scale import VM_MAX_PA, VM_MIN_PA, stress_colours

NS_SURFACE, NS_CUT, NS_BLADE = "cornea_surface", "cornea_cut", "keratome"

CUT_RGBA = (1.0, 0.5, 0.0, 0.9)
BLADE_RGBA = (0.75, 0.75, 0.8, 1.0)


def stress_colors(von_mises_pa, low_pa=VM_MIN_PA, high_pa=VM_MAX_PA):
    """(n,) Pa -> (n, 3) RGB floats in [0, 1] on the project's one stress scale
    (:mod:`corneal_cut_sim.colour_scale`, shared with the rerun recording): logarithmic, blue at
    or below low_pa (1 kPa), red at or above high_pa (1 MPa, above the puncture stress A),
    through cyan, green and yellow at each quarter of log10(stress)."""
    if not (0 < low_pa < high_pa and math.isfinite(high_pa)):
        raise ValueError(f"stress colour scale needs 0 < low < high, got {low_pa}, {high_pa}")
    return stress_colours(von_mises_pa, low_pa, high_pa) / 255.0


def triangle_points(vertices, triangles):
    """(nv, 3) vertices and (nt, 3) indices -> (3 nt, 3) corner points of a TRIANGLE_LIST."""
    return np.asarray(vertices, float)[np.asarray(triangles, int).reshape(-1)]


def _points(xyz):
    return [Point(x=a, y=b, z=c) for a, b, c in np.asarray(xyz, float).tolist()]


def marker_specs(surface, cut_triangles, blade, low_pa=VM_MIN_PA, high_pa=VM_MAX_PA):
    """The three markers as plain arrays: [(ns, corners (3 nt, 3) m, rgba, colors (3 nt, 4) or
    None)] for a :class:`~corneal_cut_sim.scenario.session.Surface`, the cut ((nt, 3) indices
    into surface.vertices) and the blade ((vertices (nv, 3) m, triangles (nt, 3)))."""
    verts = surface.vertices
    tri = np.asarray(surface.triangles, int).reshape(-1)
    rgb = stress_colors(surface.von_mises_pa, low_pa, high_pa)[tri]
    colors = np.column_stack([rgb, np.ones(len(tri))])
    return [(NS_SURFACE, triangle_points(verts, surface.triangles), (1.0, 1.0, 1.0, 1.0), colors),
            (NS_CUT, triangle_points(verts, cut_triangles), CUT_RGBA, None),
            (NS_BLADE, triangle_points(*blade), BLADE_RGBA, None)]


def _marker(ns, header, corners, rgba, colors=None):
    m = Marker()
    m.header = header
    m.ns, m.id = ns, 0
    m.type, m.action = Marker.TRIANGLE_LIST, Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = 1.0
    r, g, b, a = rgba
    m.color = ColorRGBA(r=r, g=g, b=b, a=a)
    m.points = _points(corners)
    if colors is not None:
        m.colors = [ColorRGBA(r=x, g=y, b=z, a=w) for x, y, z, w in colors.tolist()]
    return m


def tissue_markers(header, surface, cut_triangles, blade, low_pa=VM_MIN_PA,
                   high_pa=VM_MAX_PA):
    """MarkerArray message of :func:`marker_specs` (see :func:`tissue_markers_cdr`)."""
    out = MarkerArray()
    out.markers = [_marker(ns, header, c, rgba, col) for ns, c, rgba, col in
                   marker_specs(surface, cut_triangles, blade, low_pa, high_pa)]
    return out


class _Cdr:
    """Little-endian XCDR1 writer, the wire format of rmw_fastrtps (alignment counted from the
    end of the 4-byte encapsulation header)."""

    def __init__(self):
        self.parts, self.pos = [b"\x00\x01\x00\x00"], 0

    def raw(self, data, align):
        pad = -self.pos % align
        if pad and len(data):
            self.parts.append(b"\x00" * pad)
            self.pos += pad
        self.parts.append(data)
        self.pos += len(data)

    def u32(self, v):
        self.raw(np.uint32(v).tobytes(), 4)

    def i32(self, v):
        self.raw(np.int32(v).tobytes(), 4)

    def boolean(self, v):
        self.raw(b"\x01" if v else b"\x00", 1)

    def string(self, text):
        data = text.encode() + b"\x00"
        self.u32(len(data))
        self.raw(data, 1)

    def f64s(self, values):
        self.raw(np.ascontiguousarray(values, "<f8").tobytes(), 8)

    def f32s(self, values):
        self.raw(np.ascontiguousarray(values, "<f4").tobytes(), 4)

    def header(self, stamp_ns, frame_id):
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        self.i32(sec)
        self.u32(nsec)
        self.string(frame_id)

    def getvalue(self):
        return b"".join(self.parts)


def tissue_markers_cdr(stamp_ns, frame_id, surface, cut_triangles, blade, low_pa=VM_MIN_PA,
                       high_pa=VM_MAX_PA):
    """The same MarkerArray as :func:`tissue_markers`, serialised straight from the numpy
    arrays (bytes for ``Publisher.publish``): about 1 ms instead of about 25 ms of Python for
    the ~4k-point surface (tested byte for byte against rclpy's serialiser)."""
    specs = marker_specs(surface, cut_triangles, blade, low_pa, high_pa)
    w = _Cdr()
    w.u32(len(specs))
    for ns, corners, rgba, colors in specs:
        w.header(stamp_ns, frame_id)
        w.string(ns)
        w.i32(0)
        w.i32(Marker.TRIANGLE_LIST)
        w.i32(Marker.ADD)
        w.f64s([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])   # pose: identity
        w.f64s([1.0, 1.0, 1.0])                        # scale
        w.f32s(rgba)                                   # color
        w.i32(0)
        w.u32(0)                                       # lifetime: forever
        w.boolean(False)                               # frame_locked
        w.u32(len(corners))
        w.f64s(np.asarray(corners, float).reshape(-1))
        n_col = 0 if colors is None else len(colors)
        w.u32(n_col)
        if n_col:
            w.f32s(np.asarray(colors, float).reshape(-1))
        w.string("")                                   # texture_resource
        w.header(0, "")                                # texture (CompressedImage): header,
        w.string("")                                   # format,
        w.u32(0)                                       # data
        w.u32(0)                                       # uv_coordinates
        w.string("")                                   # text
        w.string("")                                   # mesh_resource
        w.string("")                                   # mesh_file: filename,
        w.u32(0)                                       # data
        w.boolean(False)                               # mesh_use_embedded_materials
    return w.getvalue()


def delete_all(header):
    """MarkerArray with a single DELETEALL marker (clears every namespace of this publisher)."""
    m = Marker()
    m.header = header
    m.action = Marker.DELETEALL
    out = MarkerArray()
    out.markers = [m]
    return out
