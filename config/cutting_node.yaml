# Parameters of the corneal_cut_sim cutting node, ROS 2 parameter file format:
#   cutting_node --ros-args --params-file config/cutting_node.yaml
# Generated from corneal_cut_sim/interface.py (python -m corneal_cut_sim.interface);
# msg_docs/README.md lists each parameter with its units and range. Physics at -1 (-1000 for signed exponents) / '':
# the config files' value. use_sim_time is the standard ROS parameter (true for bag replay).
/**:
  ros__parameters:
    use_sim_time: false
    scenario_file: ""                       # scenario YAML (SI) over the config files and under the physics parameters, e.g. the model.yaml of discrepancy ('' = none); a cutting-speed law in it acts at its velocity_m_s; its load_cell_tau_s (the sensor's lag) is not applied to the published wrench
    iop_mmhg: 15.0                          # intraocular pressure on the posterior surface (mmHg)
    mesh: realtime                          # corneal mesh preset
    material.a_pa: -1.0                     # Eq. 1 stress scale a (Pa)
    material.b: -1.0                        # Eq. 1 exponent b
    material.poisson: -1.0                  # small-strain Poisson's ratio
    material.density_kg_m3: -1.0            # tissue density (kg/m^3)
    material.equivalent_strain: ""          # Eq. 3 equivalent strain: paper (as printed) or von_mises
    material.failure_stress_pa: -1.0        # Eq. 4 failure stress A, the puncture (Pa)
    material.cutting_toughness_j_m2: -1.0   # cutting toughness G_c: work of the blade's edges per unit area of cut surface (J/m^2)
    material.cut_spacing_m: -1.0            # spacing of the cut points on the blade's mid-plane (m)
    material.cut_rise_m: -1.0               # rise of a cut point's edge traction to its peak (m)
    material.cut_release_m: -1.0            # release of a cut point's edge traction after its peak (m)
    material.puncture_layer_m: -1.0         # thickness of the posterior layer cut only after its puncture at A; 0 = none (m)
    material.iop_reference_pa: -1.0         # reference IOP P0 of the fitted IOP law: G_c and A x (P / P0)^k (Pa)
    material.iop_exponent_toughness: -1000.0 # exponent k of the fitted IOP law on G_c; 0 = none (physics only)
    material.iop_exponent_strength: -1000.0 # exponent k of the fitted IOP law on A; 0 = none (physics only)
    material.fracture_energy_j_m2: -1.0     # crack-band fracture energy; 0 = instant Eq. 4 deletion (J/m^2)
    geometry.radius_m: -1.0                 # radius of curvature of the corneal dome (m)
    geometry.diameter_m: -1.0               # corneal diameter (limbus) (m)
    geometry.thickness_m: -1.0              # corneal thickness (m)
    keratome.full_width_m: -1.0             # blade width behind the tip (m)
    keratome.full_width_at_m: -1.0          # distance from the tip to full width (m)
    keratome.thickness_m: -1.0              # blade thickness (m)
    keratome.length_m: -1.0                 # blade length behind full width (m)
    keratome.bevel_deg: -1.0                # half-angle of the edges' bevel; 0 = flat blade (deg)
    mass_scale_factor: -1.0                 # mass scaling of the explicit model
    damping_1_s: -1.0                       # mass-proportional damping (1/s)
    friction: -1.0                          # Coulomb friction coefficient blade-tissue
    frame_id: eye                           # frame of the model: poses in other known frames are transformed into it; frame of the outputs (markers; the wrench unless wrench_frame says otherwise)
    wrench_reference: frame_origin          # point the published moment is taken about: frame_origin (REP-103: the origin of the wrench's frame) or blade_tip; the same point when wrench_frame is tip_frame_id
    wrench_frame: frame_id                  # frame the wrench is expressed in: frame_id, or tip_frame_id (the blade-tip frame of the pose it answers, for body/servo_cf consumers; the moment about the tip)
    tip_frame_id: keratome_tip              # frame id of the blade-tip frame (the pose's frame): the wrench's frame with wrench_frame tip_frame_id, the child of the broadcast frame_id -> tip transform
    world_frame_id: world                   # parent frame of the static transform broadcast to frame_id; poses in it are accepted
    eye_pose_in_world: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] # pose of frame_id in world_frame_id: x y z, qx qy qz qw (broadcast as the static transform world_frame_id -> frame_id) (m, -)
    tf_timeout_s: 0.0                       # tf2 path: longest wait for the transform of a pose's frame at its stamp; 0 = what the tf buffer holds (s)
    max_blade_speed_mm_s: 10.0              # fastest blade-tip speed accepted between two poses; faster jumps are rejected (too_fast) (mm/s)
    max_angular_speed_rad_s: 2.0            # fastest blade rotation accepted between two poses (rotation_too_fast) (rad/s)
    quaternion_tolerance: 0.0001            # largest accepted | |q| - 1 | of the pose orientation
    max_time_gap_s: 0.1                     # the model advances at most this long between two poses; a longer pause in the input is skipped (s)
    mode: teleop                            # teleop: each pose answered at once from the FE's latest local model (the FE on its own thread, latest pose wins); exact: each pose stepped by the FE in order, its FE wrench published (replay, validation)
    max_force_n: 2.0                        # teleop: a published force above this is scaled down to it (the whole wrench) (N)
    max_force_step_n: 0.005                 # teleop: largest change of the published force from one pose to the next (rate limit; x pose rate = N/s) (N)
    stale_timeout_s: 0.05                   # teleop: no pose for this long is stale input: the wrench fades to zero, state FAULT until the next pose (s)
    output_ramp_s: 0.1                      # teleop: time the wrench takes to fade to zero on stale input or a solver fault, and back after recovery or a reset (s)
    executor_priority: 10                   # teleop, node process: SCHED_FIFO priority of the executor thread (the answering path) where the OS grants it; 0 = normal scheduling
    max_stiffness_n_m: 2000.0               # teleop: bound on the local model's stiffness: the eigenvalues of dF/dx are clipped to [-this, 0] (N/m)
    fe_update_max_poses: 2.0                # teleop: model time one FE update covers at most, in the client's pose intervals (the stamps' running mean gap); an FE slower than real time moves the blade to the newest pose in this time (the model is rate-independent) and stays about this many poses behind the hand
    queue_capacity: 100                     # exact: poses waiting for the solver before new ones are rejected (queue_full)
    solver_threads: 0                       # numba threads of the FE step; 0 = numba's default (one per core)
    marker_rate_hz: 20.0                    # rate of /cornea/markers; 0 = off (Hz)
    diagnostics_rate_hz: 1.0                # rate of /diagnostics (Hz)
    expected_pose_rate_hz: 0.0              # input rate status: the expected pose rate, WARN outside it by more than pose_rate_tolerance; 0 = any rate (Hz)
    pose_rate_tolerance: 0.1                # input rate status: accepted relative deviation from expected_pose_rate_hz
    pose_rate_window: 5                     # input rate status: the rate is measured over this many diagnostics reports
    stamp_min_delay_s: -1.0                 # input stamps status: ERROR for a pose stamped more than -this in the future of the node's clock (s)
    stamp_max_delay_s: 5.0                  # input stamps status: ERROR for a pose stamped more than this in the past of the node's clock (s)
    marker_stress_min_pa: 1000.0            # von Mises stress drawn blue (log scale) (Pa)
    marker_stress_max_pa: 1000000.0         # von Mises stress drawn red (log scale) (Pa)
    rerun_path: ""                          # write a rerun recording of the node's state (force, wrench, meshes at marker_rate_hz) to this .rrd file; '' = off (needs rerun-sdk)
    rerun_spawn: false                      # also stream the rerun recording to a viewer started now
    # frames.base.to_eye: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # pose of frame <name> in frame_id: x y z, qx qy qz qw; a pose in <name> is transformed into frame_id (one parameter per frame; none by default)
