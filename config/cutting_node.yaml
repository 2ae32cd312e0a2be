# Parameters of the corneal_cut_sim cutting node, ROS 2 parameter file format:
#   cutting_node --ros-args --params-file config/cutting_node.yaml
# Every parameter is declared by the node with its description and range
# (corneal_cut_sim/node.py: PARAMETERS); the values below are the defaults. SI units, except
# iop_mmhg (mmHg) and max_blade_speed_mm_s (mm/s), converted by corneal_cut_sim.units.
# use_sim_time is the standard ROS parameter (true for bag replay with /clock).
/**:
  ros__parameters:
    use_sim_time: false
    # physics (read-only: fixed when the node builds the pressurised eye)
    iop_mmhg: 15.0                        # intraocular pressure, 0-60 mmHg
    mesh: realtime                        # realtime (~1.3k hex8), refined or paper (~88k hex8)
    material.a_pa: 220000.0               # Eq. 1 stress scale a (Pa)
    material.b: 32.88                     # Eq. 1 exponent b (-)
    material.failure_stress_pa: 0.0       # Eq. 4 failure stress A (Pa), puncture; 0 = library's
    material.cutting_stress_pa: 0.0       # edge resistance (J/m^3); 0 = config/calibration.yaml
    material.cutting_rise_m: 0.0          # edge traction's rise (m); 0 = library's
    material.cutting_release_m: 0.0       # edge traction's release (m); 0 = library's
    material.puncture_length_m: 0.0       # nonlocal radius of the puncture check (m); 0 = library's
    material.poisson: 0.49                # small-strain Poisson's ratio (-)
    material.fracture_energy_j_m2: 0.0    # crack-band regularisation; 0 = instant deletion
    # frames and conventions
    frame_id: eye                         # frame of input poses and of all outputs
    wrench_reference: frame_origin        # moment about the frame origin (REP-103) or blade_tip
    # input checks (changeable at run time)
    max_blade_speed_mm_s: 10.0            # faster jumps are rejected (too_fast)
    max_angular_speed_rad_s: 2.0          # faster rotations are rejected (rotation_too_fast)
    quaternion_tolerance: 0.0001          # | |q| - 1 | accepted
    max_time_gap_s: 0.1                   # longest model interval between two poses (s)
    # threading and rates
    queue_capacity: 100                   # poses waiting for the solver; more -> queue_full
    solver_threads: 0                     # numba threads; 0 = numba's default
    marker_rate_hz: 20.0                  # /cornea/markers; 0 = off
    diagnostics_rate_hz: 1.0              # /diagnostics
    marker_stress_min_pa: 1000.0          # von Mises drawn blue (log scale)
    marker_stress_max_pa: 1000000.0       # von Mises drawn red
    # optional rerun recording of the node's state (needs rerun-sdk)
    rerun_path: ""                        # .rrd file; "" = off
    rerun_spawn: false                    # also stream to a rerun viewer started now
