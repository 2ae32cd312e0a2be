"""The stepper's arguments as numba-compatible named tuples of flat arrays and scalars.

ModelArrays: read-only, built once by :func:`model.build_model`. State: updated in place by the
stepper, allocated once per reset by :class:`solver.ExplicitSolver`. Controls: the solver's
settings and the target of one :func:`stepper.advance` call. Shapes as in :mod:`kernels`
(np cut points, nc contact nodes, nb rigid bodies, npl their planes, nbc
prescribed dofs).
"""
from typing import NamedTuple

import numpy as np


class ModelArrays(NamedTuple):
    """Read-only model arrays, SI units."""

    # mesh and elements
    X: np.ndarray            # (nn, 3) m reference coordinates
    conn: np.ndarray         # (ne, 8) connectivity
    dndx: np.ndarray         # (ne, nq, 8, 3) 1/m shape-function gradients
    wdet: np.ndarray         # (ne, nq) m^3 quadrature weights times det J
    g_mean: np.ndarray       # (ne, 1, 8, 3) 1/m volume-averaged gradients (the one-point
                             # rule's dndx; the Prony overstress's centre of any rule)
    gamma: np.ndarray        # (ne, 4, 8) hourglass vectors
    hg_scale: np.ndarray     # (ne,) m hourglass stiffness over the tangent shear modulus
    char_len: np.ndarray     # (ne,) m stable-step length
    char_len_min: float      # m the shortest of them
    rho_e: np.ndarray        # (ne,) kg/m^3 density used (mass scaling included)
    elem_mass: np.ndarray    # (ne, 8) kg lumped mass per element node
    volume: np.ndarray       # (ne,) m^3
    centroid: np.ndarray     # (ne, 3) m reference centroids
    node_ptr: np.ndarray     # (nn+1,) CSR node -> its element nodes
    node_slot: np.ndarray    # (8 ne,) 8 e + a for element e's local node a (rows of fe)
    # material: the parameter vector (material.P_*) holds every constant the kernels read
    params: np.ndarray       # (N_PARAMS,)
    eps_f: np.ndarray        # (ne,) crack-band softening strain
    prony_g: np.ndarray      # (nt,) Prony fractions of G0 (fe.viscoelastic; nt = 0: none)
    prony_tau: np.ndarray    # (nt,) s their relaxation times
    elem_blocks: np.ndarray  # (ne / LANES, rows, LANES) one-point element constants by blocks
                             # (element_kernel.block_constants)
    # loads
    facets: np.ndarray       # (nf, 4) follower-pressure facets
    facet_elem: np.ndarray   # (nf,) their elements
    facet_p: np.ndarray      # (nf,) Pa nominal pressure
    f_nodal: np.ndarray      # (nn, 3) N nodal forces
    load_t: np.ndarray       # (k,) s load amplitude table
    load_v: np.ndarray       # (k,)
    # boundary conditions
    bc_dofs: np.ndarray      # (nbc,) flat dof indices, increasing
    bc_vals: np.ndarray      # (nbc,) m prescribed displacement at amplitude 1
    bc_t: np.ndarray         # (k,) s prescribed-displacement amplitude table
    bc_v: np.ndarray         # (k,)
    bc_ptr: np.ndarray       # (nn+1,) node n's prescribed dofs: bc_dofs[bc_ptr[n]:bc_ptr[n+1]]
    # contact
    contact_nodes: np.ndarray   # (nc,) nodes in contact with the rigid bodies
    body_ptr: np.ndarray        # (nb+1,) planes of each body
    plane_cuts: np.ndarray      # (npl,) uint8, 1 for a cutting edge
    contact_stiffness: float    # N/m per node
    friction: float             # Coulomb coefficient
    friction_v_eps: float       # m/s regularising slip speed
    # the cut (fracture at the blade's edges; empty without a cut element set)
    has_cut: bool               # a cut element set exists: Eq. 4 acts through the puncture
    cut_elems: np.ndarray       # (k,) elements the edges can cut
    cut_law: np.ndarray         # (3,) peak force N, penetration of the peak m, of the cut m
    cut_k: float                # N/m penalty stiffness of a cut point
    breach_force: float         # N load on the posterior layer that punctures it (model's share)


class State(NamedTuple):
    """Solver state, updated in place by the stepper."""

    # kinematics
    x: np.ndarray            # (nn, 3) m current coordinates
    v: np.ndarray            # (nn, 3) m/s v^{n+1/2}
    v_old: np.ndarray        # (nn, 3) m/s v^{n-1/2}
    dx_prev: np.ndarray      # (nn, 3) m last increment
    mass: np.ndarray         # (nn,) kg lumped mass of the live elements
    # elements
    alive: np.ndarray        # (ne,) uint8
    node_nalive: np.ndarray  # (nn,) live elements around each node
    fe: np.ndarray           # (ne, 8, 3) N element forces
    frames: np.ndarray       # (ne, nq, 9) principal directions of C (eigen-solver warm start)
    e_int: np.ndarray        # (ne,) J work of the element forces
    e_strain: np.ndarray     # (ne,) J stored energy
    sig_vm: np.ndarray       # (ne,) Pa von Mises stress
    dt_e: np.ndarray         # (ne,) s critical step
    dmg: np.ndarray          # (ne,) damage 0..1
    eps0: np.ndarray         # (ne,) onset strain (< 0: none yet)
    # Prony overstress (fe.viscoelastic; 0 rows without a Prony series)
    visc_h: np.ndarray       # (ne, nt, 6) Pa internal 2nd Piola-Kirchhoff stresses
    visc_e: np.ndarray       # (ne, 6) Green strain at the centre, last evaluation
    visc_diss: np.ndarray    # (ne,) J viscous dissipation
    # nodal forces
    f_int: np.ndarray        # (nn, 3) N
    f_ext: np.ndarray        # (nn, 3) N
    f_contact: np.ndarray    # (nn, 3) N this step's contact forces, zero once
                             # stepper.add_contact_forces has added them to f_ext
    react: np.ndarray        # (nbc,) N reactions at the prescribed dofs
    # cut points (seeded on the blade's mid-plane when it meets the tissue, fe.cut_points)
    cpt_elem: np.ndarray     # (np,) element of each point, an element's points consecutive
    cpt_run: np.ndarray      # (nr+1,) runs of points sharing an element (cut_points.element_runs)
    cpt_n: np.ndarray        # (np, 8) its shape-function values
    cpt_gated: np.ndarray    # (np,) uint8, 1 in the posterior layer (cut after the puncture)
    cpt_chunk: np.ndarray    # (nr+1,) the runs' chunks of points (cut_points.point_chunks)
    cpt_nlo: np.ndarray      # (nch, 8) least shape-function values over each chunk
    cpt_nhi: np.ndarray      # (nch, 8) largest
    cpt_hit: np.ndarray      # (nr,) scratch: the runs with a point in contact
    node_k_contact: np.ndarray  # (nn,) N/m the springs' active stiffness on each node
    contact_k_hold: np.ndarray  # (nn,) N/m the same, held as they leave (stepper.hold_contact)
    elem_npts: np.ndarray    # (ne,) points on each element's section
    cpt_cut: np.ndarray      # (np,) uint8, 1 once cut
    cpt_gmax: np.ndarray     # (np,) m largest penetration
    elem_ncut: np.ndarray    # (ne,) cut points per element
    # rigid bodies (placed by the solver's set_body_motion)
    plane_p: np.ndarray      # (npl, 3) m plane points at t = 0
    plane_n: np.ndarray      # (npl, 3) unit outward normals
    body_v: np.ndarray       # (nb, 3) m/s
    body_ref: np.ndarray     # (nb, 3) m moment reference at t = 0
    body_wrench: np.ndarray  # (nb, 6) N, N m on each body
    body_impulse: np.ndarray  # (nb, 6) N s, N m s: time integral of body_wrench
    # the global stable-step estimate's power iteration (fe.global_step)
    gs_v: np.ndarray         # (nn, 3) the iterate, M-normalised
    gs_v0: np.ndarray        # (nn, 3) its fixed start (fe.global_step.initial_iterate)
    gs_k: np.ndarray         # (nn,) N/m contact_k_hold at its last update
    gs_w: np.ndarray         # (nn, 3) scratch: M^-1 K v
    gs_x: np.ndarray         # (nn, 3) m scratch: the probed coordinates
    gs_fe: np.ndarray        # (ne, 8, 3) N scratch: the probe's element forces
    gs_frames: np.ndarray    # (ne, nq, 9) scratch: the probe's eigen-solver frames
    gs_elem: np.ndarray      # (7, ne) scratch: the probe's e_int, e_strain, sig_vm, dt_e, dmg,
                             # eps0; row 6 the damage the step's element forces saw
    # bookkeeping
    en: np.ndarray           # (N_EN,) J energies
    clock: np.ndarray        # (N_CK,) time, step, damping...


class Controls(NamedTuple):
    """Solver settings and the target of one advance call."""

    damping: float      # 1/s mass-proportional damping alpha
    adaptive_dr: bool   # Underwood's adaptive dynamic relaxation instead of alpha
    dt_max: float       # s upper bound of the adaptive step
    dt_fixed: float     # s fixed step (0: adaptive)
    safety: float       # fraction of the critical step used
    t_end: float        # s target time
    max_steps: int      # at most this many steps
    hold_time: float    # s loads held at their value at this time
    global_every: int   # steps between two power iterations of the global stable-step
                        # estimate (fe.global_step); 0: the element bound alone
    land: bool          # True: the steps are balanced to land on t_end; False: full steps
                        # while one fits, the call ends less than a step before t_end
