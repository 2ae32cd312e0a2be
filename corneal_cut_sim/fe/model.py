"""Model: the flat, read-only arrays the kernels need, built once from mesh, material and loads."""
import math
from dataclasses import dataclass, field

import numpy as np

from corneal_cut_sim.fe.bundles import ModelArrays
from corneal_cut_sim.fe.element_kernel import block_constants
from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.hex8 import (hourglass_vectors, lumped_mass_weights, mean_gradient,
                                     reference_gradients)
from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import HexMesh, check_mesh

_RAMP = (np.array([0.0, 1.0]), np.array([1.0, 1.0]))


@dataclass
class RigidBody:
    """A translating rigid convex body: the intersection of half-spaces.

    planes: list of (point m, unit outward normal) at t = 0; velocity (3,) m/s; reference (3,) m,
    the point (moving with the body) about which its moment is reported. cutting_planes: indices
    of the planes that are cutting edges (they cut the cut points, see Loads).
    """

    planes: list
    velocity: tuple = (0.0, 0.0, 0.0)
    reference: tuple = (0.0, 0.0, 0.0)
    cutting_planes: tuple = ()


@dataclass
class Loads:
    """Loads and boundary conditions, SI units.

    pressures: list of (facet set name, pressure Pa); follower, positive against the normal.
    nodal_forces: (nn, 3) N or None. Both scaled by the amplitude table load_amplitude
    (times s, values -). fixed: list of (node set name, dofs string such as 'xyz').
    prescribed: list of (node set, dofs, displacement m) scaled by bc_amplitude; the
    displacement is a scalar or an array (nodes in the set, len(dofs)).
    planes: rigid half-spaces as (point m, unit normal into the free side, velocity m/s);
    bodies: RigidBody list (convex polyhedra such as the keratome); both in penalty contact
    with the nodes of node set contact_set; contact_stiffness N/m per node
    (default: 10 x the P-wave modulus times the mean element size); friction: Coulomb
    coefficient (default 0), regularised below the slip speed friction_v_eps (m/s).
    cut_elem_set: an element set the blade's cutting planes cut (fracture): the blade meets it
    through cut points that the solver seeds on the blade's mid-plane when the blade reaches
    the tissue (fe.cut_points; :meth:`ExplicitSolver.seed_cut_plane`), not through its nodes
    (leave them out of contact_set). A point pushed by a cutting plane follows a triangular
    cohesive law in its penetration: peak force 2 G_c s^2 / (r + L) reached over r, the
    material's cut_rise_m, released over L, its cut_release_m; then it is cut. Each point takes
    the work G_c s^2 (G_c the material's cutting_toughness_j_m2, s its cut_spacing_m), so the
    work is G_c per unit area of cut surface on every mesh; an element loses stiffness in
    proportion to the cut fraction of its section's points and is deleted when all are cut.
    cut_layer_set: the facet set of the posterior surface: the points within the material's
    puncture_layer_m t_L of it (the posterior layer) are cut only after its puncture, when the
    load F_L of the blade on the intact layer (the sum of the normal contact forces on its
    points) reaches A t_L^2 (Eq. 4 on the layer's stress F_L / t_L^2: a concentrated load
    spreads over about one thickness of a thin layer); None = no such layer. cut_mirror_half:
    the model is the b >= 0 half of one mirror-symmetric about the cut's centre line b = 0 (the
    blade's width direction): it carries half of the layer's load, so the puncture is at half
    of A t_L^2 on its points.
    """

    pressures: list = field(default_factory=list)
    nodal_forces: np.ndarray = None
    load_amplitude: tuple = _RAMP
    fixed: list = field(default_factory=list)
    prescribed: list = field(default_factory=list)
    bc_amplitude: tuple = _RAMP
    planes: list = field(default_factory=list)
    bodies: list = field(default_factory=list)
    contact_set: str = None
    contact_stiffness: float = None
    friction: float = 0.0
    friction_v_eps: float = 1e-6
    cut_elem_set: str = None
    cut_layer_set: str = None
    cut_mirror_half: bool = False


@dataclass
class Model:
    """A hex8 model, built by :func:`build_model`: the mesh, the material, the integration rule,
    the kernels' read-only arrays (:class:`bundles.ModelArrays`, also read as attributes of the
    model: ``model.dndx``) and the rigid bodies' placement at t = 0 (plane_p, plane_n (npl, 3),
    body_v, body_ref (nb, 3); the solver's state starts from them) and the facet set of the
    posterior layer of the cut (Loads.cut_layer_set)."""

    mesh: HexMesh
    material: CorneaMaterial
    rule: str
    arrays: ModelArrays
    plane_p: np.ndarray
    plane_n: np.ndarray
    body_v: np.ndarray
    body_ref: np.ndarray
    cut_layer_set: str = None

    def __getattr__(self, name):
        arrays = self.__dict__.get("arrays")
        if arrays is not None and name in ModelArrays._fields:
            return getattr(arrays, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def mass_scaling(self):
        """Mean element mass-scaling factor (rho used / physical rho)."""
        return float(np.mean(self.rho_e) / self.material.density_kg_m3)


def _finite(name, arr):
    arr = np.asarray(arr, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise FEInputError(f"{name} contains NaN or Inf")
    return arr


def _amplitude(name, table):
    t, v = (_finite(f"{name} times", table[0]), _finite(f"{name} values", table[1]))
    if t.ndim != 1 or t.shape != v.shape or t.size < 1:
        raise FEInputError(f"{name} must be two 1-D arrays of equal length")
    if np.any(np.diff(t) <= 0):
        raise FEInputError(f"{name} times must increase strictly")
    return t.copy(), v.copy()


def _dofs(mesh, set_name, dofs):
    if set_name not in mesh.node_sets:
        raise FEInputError(f"unknown node set {set_name!r}; known: {sorted(mesh.node_sets)}")
    comp = ["xyz".index(c) for c in dofs if c in "xyz"]
    if len(comp) != len(dofs) or not comp:
        raise FEInputError(f"dofs must be letters of 'xyz', got {dofs!r}")
    nodes = np.asarray(mesh.node_sets[set_name], dtype=np.int64)
    return (nodes[:, None] * 3 + np.array(comp)[None, :]).ravel()


def characteristic_length(mean_grad):
    """Stable-step length (ne,) m: L = 1 / sqrt(2 B:B), B the mean gradient (ne, 8, 3)
    (Flanagan-Belytschko). The element's highest frequency is bounded by
    omega^2 <= 8 (M / rho) B:B, so dt = 2 / omega = L / c with c the P-wave speed. For a cube of
    side h, L = h / sqrt(3).
    """
    return 1.0 / np.sqrt(2.0 * np.einsum("eai,eai->e", mean_grad, mean_grad))


def build_model(mesh, material, loads=None, rule="reduced", hourglass=0.05,
                mass_scale_target_dt=None, mass_scale_factor=1.0, mass_scale_quantile=0.0):
    """Precompute everything in the reference configuration.

    rule: 'reduced' (one point + Flanagan-Belytschko hourglass control, coefficient
    ``hourglass``) or 'full' (2x2x2, no hourglass control). Mass scaling: density is multiplied
    by mass_scale_factor, and further, per element, so that the initial critical step is at least
    mass_scale_target_dt (s) when that is given, and at least the mass_scale_quantile-quantile
    (0..1) of the elements' initial critical steps (selective mass scaling: the few smallest
    elements stop setting the step; a fraction q of the elements gets more mass, and halving
    mass_scale_factor still halves every density).
    """
    loads = loads or Loads()
    check_mesh(mesh)
    if not isinstance(material, CorneaMaterial):
        raise FEInputError("material must be a CorneaMaterial")
    if not (mass_scale_factor > 0 and math.isfinite(mass_scale_factor)):
        raise FEInputError(f"mass_scale_factor must be positive, got {mass_scale_factor!r}")
    if not (hourglass >= 0 and math.isfinite(hourglass)):
        raise FEInputError(f"hourglass coefficient must be >= 0, got {hourglass!r}")
    nodes = np.ascontiguousarray(mesh.nodes, dtype=np.float64)
    elems = np.ascontiguousarray(mesh.elems, dtype=np.int64)
    ne, nn = elems.shape[0], nodes.shape[0]
    coords = nodes[elems]
    g_full, w_full, detj = reference_gradients(coords, "full")  # computed once, reused below
    if np.any(detj <= 0):
        raise FEInputError(f"inverted element(s) at Gauss points: {np.flatnonzero((detj <= 0).any(1))[:10].tolist()}")
    g_mean = mean_gradient(g_full, w_full)
    g_mean1 = np.ascontiguousarray(g_mean[:, None])  # as a one-point rule's dndx (ne, 1, 8, 3)
    volume = w_full.sum(axis=1)
    if rule == "reduced":
        dndx, wdet = g_mean1, volume[:, None]
    elif rule == "full":
        dndx, wdet = g_full, w_full
    else:
        raise FEInputError(f"unknown integration rule {rule!r}: use 'reduced' or 'full'")
    gamma = hourglass_vectors(coords, g_mean) if rule == "reduced" else np.zeros((ne, 4, 8))
    hg_scale = hourglass * volume * np.einsum("eai,eai->e", g_mean, g_mean)
    char_len = characteristic_length(g_mean)
    rho = material.density_kg_m3 * mass_scale_factor
    modulus = material.bulk_modulus + 4.0 / 3.0 * material.shear_modulus0
    rho_e = np.full(ne, rho)
    if mass_scale_target_dt is not None:
        if not (mass_scale_target_dt > 0 and math.isfinite(mass_scale_target_dt)):
            raise FEInputError(f"mass_scale_target_dt must be positive, got {mass_scale_target_dt!r}")
        rho_e = np.maximum(rho_e, modulus * (mass_scale_target_dt / char_len) ** 2)
    if not 0.0 <= mass_scale_quantile <= 1.0:
        raise FEInputError(f"mass_scale_quantile must lie in [0, 1], got {mass_scale_quantile!r}")
    if mass_scale_quantile > 0.0:
        dt0 = char_len * np.sqrt(rho_e / modulus)  # initial critical steps (unstrained)
        rho_e = np.maximum(rho_e, modulus * (np.quantile(dt0, mass_scale_quantile) / char_len) ** 2)
    elem_mass = rho_e[:, None] * lumped_mass_weights(coords)
    # CSR node -> its rows of the element forces
    flat = elems.ravel()
    order = np.argsort(flat, kind="stable")
    node_ptr = np.zeros(nn + 1, dtype=np.int64)
    node_ptr[1:] = np.cumsum(np.bincount(flat, minlength=nn))
    node_slot = order.astype(np.int64)  # element e's node a is row 8 e + a of fe (ne, 8, 3)
    # loads
    fac, fel, fp = [np.zeros((0, 4), np.int64)], [np.zeros(0, np.int64)], [np.zeros(0)]
    for name, p in loads.pressures:
        if name not in mesh.facet_sets:
            raise FEInputError(f"unknown facet set {name!r}; known: {sorted(mesh.facet_sets)}")
        p = float(_finite(f"pressure on {name}", p))
        fs = mesh.facet_sets[name]
        fac.append(mesh.facet_nodes(name).astype(np.int64))
        fel.append(fs[:, 0].astype(np.int64))
        fp.append(np.full(len(fs), p))
    f_nodal = np.zeros((nn, 3)) if loads.nodal_forces is None else _finite("nodal_forces", loads.nodal_forces)
    if f_nodal.shape != (nn, 3):
        raise FEInputError(f"nodal_forces must have shape ({nn}, 3), got {f_nodal.shape}")
    load_t, load_v = _amplitude("load_amplitude", loads.load_amplitude)
    bc_t, bc_v = _amplitude("bc_amplitude", loads.bc_amplitude)
    dofs, vals = [np.zeros(0, np.int64)], [np.zeros(0)]
    for name, comps in loads.fixed:
        d = _dofs(mesh, name, comps)
        dofs.append(d)
        vals.append(np.zeros(d.size))
    for name, comps, disp in loads.prescribed:
        d = _dofs(mesh, name, comps)
        disp = _finite(f"prescribed displacement on {name}", disp)
        try:  # a scalar, one value per dof letter, or an array (nodes in set, letters)
            disp = np.broadcast_to(disp, (d.size // len(comps), len(comps)))
        except ValueError:
            raise FEInputError(f"prescribed displacement on {name} has shape {disp.shape}, expected "
                               f"a scalar or ({d.size // len(comps)}, {len(comps)})") from None
        dofs.append(d)
        vals.append(disp.ravel().copy())
    bc_dofs, bc_vals = np.concatenate(dofs), np.concatenate(vals)
    contact_nodes, body_ptr, plane_p, plane_n, plane_cuts, body_v, body_ref, k_pen = _contact(
        mesh, loads, material, volume)
    cut_elems, cut_law, cut_k, breach_force, plane_cuts = _cut_law(mesh, loads, material,
                                                                   k_pen, volume, plane_cuts)
    # a dof named twice keeps its last definition; the dofs in increasing order (node by node)
    _, last = np.unique(bc_dofs[::-1], return_index=True)
    keep = bc_dofs.size - 1 - last
    bc_ptr = np.searchsorted(bc_dofs[keep] // 3, np.arange(nn + 1)).astype(np.int64)
    arrays = ModelArrays(
        X=nodes.copy(), conn=elems, dndx=dndx, wdet=wdet, g_mean=g_mean1, gamma=np.ascontiguousarray(gamma),
        hg_scale=hg_scale, char_len=char_len,
        char_len_min=float(char_len.min()) if char_len.size else math.inf,
        rho_e=rho_e, elem_mass=elem_mass, volume=volume,
        centroid=np.ascontiguousarray(coords.mean(axis=1)), node_ptr=node_ptr,
        node_slot=node_slot,
        params=material.params(), eps_f=_softening_strain(material, volume),
        **_prony(material),
        elem_blocks=block_constants(nodes, elems, dndx, gamma, wdet, hg_scale, char_len, rho_e),
        facets=np.concatenate(fac), facet_elem=np.concatenate(fel), facet_p=np.concatenate(fp),
        f_nodal=f_nodal, load_t=load_t, load_v=load_v,
        bc_dofs=bc_dofs[keep], bc_vals=bc_vals[keep], bc_t=bc_t, bc_v=bc_v, bc_ptr=bc_ptr,
        contact_nodes=contact_nodes, body_ptr=body_ptr, plane_cuts=plane_cuts,
        contact_stiffness=k_pen, friction=float(loads.friction),
        friction_v_eps=float(loads.friction_v_eps),
        has_cut=loads.cut_elem_set is not None, cut_elems=cut_elems, cut_law=cut_law,
        cut_k=cut_k, breach_force=breach_force)
    return Model(mesh=mesh, material=material, rule=rule, arrays=arrays, plane_p=plane_p,
                 plane_n=plane_n, body_v=body_v, body_ref=body_ref,
                 cut_layer_set=loads.cut_layer_set)


def _cut_law(mesh, loads, material, k_pen, volume, plane_cuts):
    """The cut law: elements (k,) that can be cut, law (3,) = (peak force N, penetration of the
    peak m, of the cut m), penalty stiffness of a point N/m, the layer's load that punctures it
    (N, the model's share; inf without a layer) and the plane flags (zeroed if the edges never
    cut)."""
    none = np.zeros(0, np.int64)
    name = loads.cut_elem_set
    if name is None:
        return none, np.zeros(3), 0.0, math.inf, plane_cuts
    if name not in mesh.elem_sets:
        raise FEInputError(f"unknown element set {name!r}; known: {sorted(mesh.elem_sets)}")
    elems = np.asarray(mesh.elem_sets[name], dtype=np.int64)
    s, rise, release = material.cut_spacing_m, material.cut_rise_m, material.cut_release_m
    # a point's share of the nodes' penalty: the same stiffness per unit area of the plane
    k_pt = k_pen * s * s / float(np.mean(volume[elems])) ** (2.0 / 3.0)
    gc = material.cutting_toughness_j_m2
    if not math.isfinite(gc):  # edges that never cut: the points are plain contact
        plane_cuts, gc = np.zeros_like(plane_cuts), 0.0
    cap = 2.0 * gc * s * s / (rise + release)
    d_peak = max(rise, cap / k_pt)
    breach = math.inf
    if loads.cut_layer_set is not None:
        if loads.cut_layer_set not in mesh.facet_sets:
            raise FEInputError(f"unknown facet set {loads.cut_layer_set!r}; known: "
                               f"{sorted(mesh.facet_sets)}")
        share = 0.5 if loads.cut_mirror_half else 1.0
        breach = share * material.failure_stress_pa * material.puncture_layer_m ** 2
    return elems, np.array([cap, d_peak, d_peak + release]), float(k_pt), breach, plane_cuts


def _prony(material):
    """{'prony_g': (nt,), 'prony_tau': (nt,) s}: the material's Prony terms (fe.viscoelastic)."""
    return {"prony_g": np.array(material.prony_g, float).reshape(-1),
            "prony_tau": np.array(material.prony_tau_s, float).reshape(-1)}


def _softening_strain(material, volume):
    """Crack-band softening strain per element, eps_f = 2 G_c / (A h), h = V^(1/3); (ne,)."""
    A, gc = material.failure_stress_pa, material.fracture_energy_j_m2
    if gc == 0.0 or not math.isfinite(A):
        return np.zeros(volume.shape[0])
    return 2.0 * gc / (A * np.cbrt(volume))


def _contact(mesh, loads, material, volume):
    """Flat contact arrays: nodes (k,), body_ptr (nb+1,), plane points/normals (np, 3), plane
    cutting flags (np,) uint8, body velocities and reference points (nb, 3), penalty stiffness
    N/m."""
    bodies = [RigidBody([(p[0], p[1])], p[2] if len(p) > 2 else (0.0, 0.0, 0.0), p[0])
              for p in loads.planes] + list(loads.bodies)
    if not (math.isfinite(loads.friction) and loads.friction >= 0):
        raise FEInputError(f"friction coefficient must be >= 0, got {loads.friction!r}")
    if not (loads.friction_v_eps > 0):
        raise FEInputError(f"friction_v_eps must be positive, got {loads.friction_v_eps!r}")
    if bodies and loads.contact_set is None:
        raise FEInputError("contact planes or bodies given without a contact_set of nodes")
    nodes = np.zeros(0, np.int64)
    if loads.contact_set is not None:
        if loads.contact_set not in mesh.node_sets:
            raise FEInputError(f"unknown node set {loads.contact_set!r}; known: {sorted(mesh.node_sets)}")
        nodes = np.asarray(mesh.node_sets[loads.contact_set], dtype=np.int64)
    ptr, pts, nrms, vel, ref, cuts = [0], [], [], [], [], []
    for body in bodies:
        if not body.planes:
            raise FEInputError("a rigid body needs at least one plane")
        flags = np.zeros(len(body.planes), np.uint8)
        for j in body.cutting_planes:
            if not 0 <= j < len(body.planes):
                raise FEInputError(f"cutting plane index {j} out of range for a body of "
                                   f"{len(body.planes)} planes")
            flags[j] = 1
        cuts.append(flags)
        for point, normal in body.planes:
            nrm = _finite("contact plane normal", normal)
            if np.linalg.norm(nrm) == 0:
                raise FEInputError("contact plane normal must be non-zero")
            pts.append(_finite("contact plane point", point))
            nrms.append(nrm / np.linalg.norm(nrm))
        ptr.append(len(pts))
        vel.append(_finite("rigid body velocity", body.velocity))
        ref.append(_finite("rigid body reference point", body.reference))
    k = loads.contact_stiffness
    if k is None:
        modulus = material.bulk_modulus + 4.0 / 3.0 * material.shear_modulus0
        k = 10.0 * modulus * float(np.mean(volume)) ** (1.0 / 3.0)
    if not (math.isfinite(k) and k > 0):
        raise FEInputError(f"contact_stiffness must be positive, got {k!r}")
    shape = lambda a: np.array(a, dtype=np.float64).reshape(-1, 3)  # noqa: E731
    plane_cuts = np.concatenate(cuts) if cuts else np.zeros(0, np.uint8)
    return (nodes, np.array(ptr, dtype=np.int64), shape(pts), shape(nrms), plane_cuts, shape(vel),
            shape(ref), float(k))
