"""The node's outside interface as plain data (no ROS import): topics with their message types
and QoS, and the node parameters with their units and the config field each one sets.

Everything that names a topic or a parameter derives from this table: the node
(:mod:`corneal_cut_sim.node` turns :class:`Qos` into an rclpy QoSProfile), the bag writer and
replay, and the generated parts of msg_docs/README.md and config/cutting_node.yaml
(``python -m corneal_cut_sim.interface`` rewrites them; a test checks they are current).

Unset. A physics parameter whose default is its sentinel, a value below its range
(:data:`UNSET` = -1 for a non-negative number, :data:`UNSET_SIGNED` = -1000 for one that may be
negative, ``""`` for text), takes its value from the config files (material, calibration); :func:`config_overrides` maps
the sentinel to "not given" at the node's edge, the only place it is read. Units: SI, except
``iop_mmhg`` (mmHg) and ``max_blade_speed_mm_s`` (mm/s), converted by :mod:`corneal_cut_sim.units`.
"""
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from corneal_cut_sim.errors import InputError
from corneal_cut_sim.fe.material import KAPPA
from corneal_cut_sim.frames import FRAME_PARAMETER, IDENTITY
from corneal_cut_sim.scenario.eye_mesh import PRESETS
from corneal_cut_sim.scenario.insertion import InsertionConfig
from corneal_cut_sim.units import m_s_to_mm_s, mm_s_to_m_s, mmhg_to_pa, pa_to_mmhg

#: sentinel default of a non-negative numeric physics parameter: unset, the config files' value
UNSET = -1
#: sentinel default of a numeric physics parameter whose range takes negative values
UNSET_SIGNED = -1000
#: sentinel default of a text physics parameter
UNSET_TEXT = ""


# -- topics ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Qos:
    """A QoS profile as plain data: reliability 'reliable' or 'best_effort', KEEP_LAST depth,
    durability 'volatile' or 'transient_local'."""

    reliability: str
    depth: int
    durability: str = "volatile"

    def words(self):
        """'best effort, keep last 1000, volatile' (the wording of msg_docs)."""
        return (f"{self.reliability.replace('_', ' ')}, keep last {self.depth}, "
                f"{self.durability.replace('_', ' ')}")


@dataclass(frozen=True)
class Topic:
    """A topic or service: name, type, kind ('subscription', 'publisher', 'service' for the
    node's own; 'bag' for one found only in bags or on the replay harness), QoS, msg_docs file."""

    name: str
    type: str
    kind: str
    qos: Qos = None
    doc: str = None


POSE = Topic("/keratome/measured_cp", "geometry_msgs/msg/PoseStamped", "subscription",
             Qos("best_effort", 1000), "keratome_measured_cp.md")
WRENCH = Topic("/keratome/tissue_cf", "geometry_msgs/msg/WrenchStamped", "publisher",
               Qos("reliable", 100), "keratome_tissue_cf.md")
MARKERS = Topic("/cornea/markers", "visualization_msgs/msg/MarkerArray", "publisher",
                Qos("reliable", 1, "transient_local"), "cornea_markers.md")
#: CRTK operating state, as a std_msgs stand-in for crtk_msgs/OperatingState
OPERATING_STATE = Topic("/keratome/operating_state", "std_msgs/msg/String", "publisher",
                        Qos("reliable", 1, "transient_local"), "keratome_operating_state.md")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "publisher",
                    Qos("reliable", 10), "diagnostics.md")
RESET = Topic("~/reset", "std_srvs/srv/Trigger", "service", None, "reset.md")
CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", "bag", Qos("reliable", 10))
MEASURED_CF = Topic("/keratome/measured_cf", "geometry_msgs/msg/WrenchStamped", "bag")
#: published only where tf2_msgs is installed (kind 'tf'): the tip at the pose rate and the
#: static world -> eye, with tf2's broadcaster QoS
TF = Topic("/tf", "tf2_msgs/msg/TFMessage", "tf", Qos("reliable", 100))
TF_STATIC = Topic("/tf_static", "tf2_msgs/msg/TFMessage", "tf",
                  Qos("reliable", 1, "transient_local"))

#: the node's own interfaces, in the order of the msg_docs index
NODE_TOPICS = (POSE, WRENCH, MARKERS, OPERATING_STATE, DIAGNOSTICS, RESET)


# -- parameters -----------------------------------------------------------------------------
def _same(value):
    return value


@dataclass(frozen=True)
class Parameter:
    """One node parameter. default: its ROS-typed default (:data:`UNSET` / :data:`UNSET_TEXT`
    for a physics parameter the config files supply); units: of the parameter's value; bounds:
    (min, max) of a set value, a tuple of choices, or a constraint in words; field: the dotted
    InsertionConfig path it sets (None for a node setting); to_si / from_si: the unit edge."""

    name: str
    default: object
    description: str
    units: str
    bounds: object = None
    read_only: bool = True
    field: str = None
    to_si: Callable = _same
    from_si: Callable = _same

    @property
    def from_config(self):
        """True if an unset value leaves the config files' value in place."""
        return self.field is not None and not isinstance(self.default, bool) \
            and self.default in (UNSET, UNSET_SIGNED, UNSET_TEXT)

    def ros_bounds(self):
        """Bounds as declared to ROS: a numeric range widened to take the sentinel, choices
        with the sentinel added."""
        b = self.bounds
        if not self.from_config or b is None or isinstance(b, str):
            return b
        if isinstance(b[0], str):
            return (UNSET_TEXT, *b)
        return (self.default, b[1])

    def ros_description(self):
        """The description declared to ROS: text, units, and what unset means."""
        text = f"{self.description} ({self.units})" if self.units != "-" else self.description
        if self.from_config:
            unset = "''" if isinstance(self.default, str) else str(self.default)
            text += f"; {unset} = from the config files"
        return text

    def resolve(self, value):
        """The SI value of a set parameter, None if unset; InputError outside the bounds."""
        if self.from_config and value == self.default and type(value) is type(self.default):
            return None
        b = self.bounds
        if isinstance(b, tuple) and b and isinstance(b[0], str):
            if value not in b:
                raise InputError(f"parameter {self.name} must be one of {list(b)}, got {value!r}")
        elif isinstance(b, tuple) and not (b[0] <= value <= b[1]):
            raise InputError(f"parameter {self.name} must lie in [{b[0]:g}, {b[1]:g}] "
                             f"{self.units}, got {value!r}")
        return self.to_si(value)


def _physics(name, description, units, bounds, field=None, default=None, **kw):
    """A read-only physics parameter; default None: the sentinel of its type (unset)."""
    if default is None:
        if isinstance(bounds[0], str):
            default = UNSET_TEXT
        else:
            default = type(bounds[0])(UNSET if bounds[0] >= 0 else UNSET_SIGNED)
    return Parameter(name, default, description, units, bounds, True, field or name, **kw)


_LIB = InsertionConfig()
#: the constraint of a frame name parameter
FRAME_NAME = "a tf frame id"
#: the constraint of a transform parameter
TRANSFORM = "7 numbers: x y z (m), qx qy qz qw (a unit quaternion)"

PARAMETERS = {p.name: p for p in (
    # physics: fixed when the node builds the pressurised eye
    Parameter("scenario_file", "", "scenario YAML (SI) over the config files and under the "
              "physics parameters, e.g. the model.yaml of discrepancy ('' = none); a "
              "cutting-speed law in it acts at its velocity_m_s; its load_cell_tau_s (the "
              "sensor's lag) is not applied to the published wrench", "-",
              "a YAML file path or ''"),
    _physics("iop_mmhg", "intraocular pressure on the posterior surface", "mmHg", (0.0, 60.0),
             "iop_pa", default=pa_to_mmhg(_LIB.iop_pa), to_si=mmhg_to_pa, from_si=pa_to_mmhg),
    _physics("mesh", "corneal mesh preset", "-", tuple(PRESETS), default=_LIB.mesh),
    _physics("material.a_pa", "Eq. 1 stress scale a", "Pa", (1e3, 1e8)),
    _physics("material.b", "Eq. 1 exponent b", "-", (1e-3, 500.0)),
    _physics("material.poisson", "small-strain Poisson's ratio", "-", (0.0, 0.4999)),
    _physics("material.density_kg_m3", "tissue density", "kg/m^3", (1.0, 1e5)),
    _physics("material.equivalent_strain", "Eq. 3 equivalent strain: paper (as printed) or "
             "von_mises", "-", tuple(KAPPA)),
    _physics("material.failure_stress_pa", "Eq. 4 failure stress A, the puncture", "Pa",
             (1.0, 1e10)),
    _physics("material.cutting_toughness_j_m2", "cutting toughness G_c: work of the blade's "
             "edges per unit area of cut surface", "J/m^2", (0.0, 1e6)),
    _physics("material.cut_spacing_m", "spacing of the cut points on the blade's mid-plane",
             "m", (1e-7, 1e-3)),
    _physics("material.cut_rise_m", "rise of a cut point's edge traction to its peak", "m",
             (0.0, 0.01)),
    _physics("material.cut_release_m", "release of a cut point's edge traction after its "
             "peak", "m", (1e-7, 0.01)),
    _physics("material.puncture_layer_m", "thickness of the posterior layer cut only after "
             "its puncture at A; 0 = none", "m", (0.0, 0.01)),
    _physics("material.iop_reference_pa", "reference IOP P0 of the fitted IOP law: G_c and A "
             "x (P / P0)^k", "Pa", (0.0, 1e5)),
    _physics("material.iop_exponent_toughness", "exponent k of the fitted IOP law on G_c; "
             "0 = none (physics only)", "-", (-20.0, 20.0)),
    _physics("material.iop_exponent_strength", "exponent k of the fitted IOP law on A; "
             "0 = none (physics only)", "-", (-20.0, 20.0)),
    _physics("material.fracture_energy_j_m2", "crack-band fracture energy; 0 = instant Eq. 4 "
             "deletion", "J/m^2", (0.0, 1e4)),
    _physics("geometry.radius_m", "radius of curvature of the corneal dome", "m", (1e-3, 0.1)),
    _physics("geometry.diameter_m", "corneal diameter (limbus)", "m", (1e-3, 0.1)),
    _physics("geometry.thickness_m", "corneal thickness", "m", (1e-5, 0.01)),
    _physics("keratome.full_width_m", "blade width behind the tip", "m", (1e-4, 0.02)),
    _physics("keratome.full_width_at_m", "distance from the tip to full width", "m",
             (1e-4, 0.02)),
    _physics("keratome.thickness_m", "blade thickness", "m", (1e-6, 0.005)),
    _physics("keratome.length_m", "blade length behind full width", "m", (1e-4, 0.05)),
    _physics("keratome.bevel_deg", "half-angle of the edges' bevel; 0 = flat blade", "deg",
             (0.0, 89.9)),
    _physics("mass_scale_factor", "mass scaling of the explicit model", "-", (1.0, 1e8)),
    _physics("damping_1_s", "mass-proportional damping", "1/s", (0.0, 1e6)),
    _physics("friction", "Coulomb friction coefficient blade-tissue", "-", (0.0, 10.0)),
    # frames and conventions
    Parameter("frame_id", "eye", "frame of the model: poses in other known frames are "
              "transformed into it; frame of the outputs (markers; the wrench unless "
              "wrench_frame says otherwise)", "-", None),
    Parameter("wrench_reference", "frame_origin", "point the published moment is taken "
              "about: frame_origin (REP-103: the origin of the wrench's frame) or blade_tip; "
              "the same point when wrench_frame is tip_frame_id", "-",
              ("frame_origin", "blade_tip")),
    Parameter("wrench_frame", "frame_id", "frame the wrench is expressed in: frame_id, or "
              "tip_frame_id (the blade-tip frame of the pose it answers, for body/servo_cf "
              "consumers; the moment about the tip)", "-", ("frame_id", "tip_frame_id")),
    Parameter("tip_frame_id", "keratome_tip", "frame id of the blade-tip frame (the pose's "
              "frame): the wrench's frame with wrench_frame tip_frame_id, the child of the "
              "broadcast frame_id -> tip transform", "-", FRAME_NAME),
    Parameter("world_frame_id", "world", "parent frame of the static transform broadcast to "
              "frame_id; poses in it are accepted", "-", FRAME_NAME),
    Parameter("eye_pose_in_world", IDENTITY, "pose of frame_id in world_frame_id: x y z, "
              "qx qy qz qw (broadcast as the static transform world_frame_id -> frame_id)",
              "m, -", TRANSFORM),
    Parameter("tf_timeout_s", 0.0, "tf2 path: longest wait for the transform of a pose's "
              "frame at its stamp; 0 = what the tf buffer holds", "s", (0.0, 1.0)),
    # input checks (changeable at run time)
    Parameter("max_blade_speed_mm_s", 10.0, "fastest blade-tip speed accepted between two "
              "poses; faster jumps are rejected (too_fast)", "mm/s", (1e-3, 1e4), False,
              to_si=mm_s_to_m_s, from_si=m_s_to_mm_s),
    Parameter("max_angular_speed_rad_s", 2.0, "fastest blade rotation accepted between two "
              "poses (rotation_too_fast)", "rad/s", (1e-3, 1e3), False),
    Parameter("quaternion_tolerance", 1e-4, "largest accepted | |q| - 1 | of the pose "
              "orientation", "-", (1e-12, 0.1), False),
    Parameter("max_time_gap_s", 0.1, "the model advances at most this long between two "
              "poses; a longer pause in the input is skipped", "s", (1e-4, 10.0), False),
    # teleoperation: the answer at once, and its guard (changeable at run time)
    Parameter("mode", "teleop", "teleop: each pose answered at once from the FE's latest "
              "local model (the FE on its own thread, latest pose wins); exact: each pose "
              "stepped by the FE in order, its FE wrench published (replay, validation)", "-",
              ("teleop", "exact")),
    Parameter("max_force_n", 2.0, "teleop: a published force above this is scaled down to "
              "it (the whole wrench)", "N", (1e-3, 100.0), False),
    Parameter("max_force_step_n", 0.005, "teleop: largest change of the published force from "
              "one pose to the next (rate limit; x pose rate = N/s)", "N", (1e-6, 100.0), False),
    Parameter("stale_timeout_s", 0.05, "teleop: no pose for this long is stale input: the "
              "wrench fades to zero, state FAULT until the next pose", "s", (1e-3, 10.0), False),
    Parameter("output_ramp_s", 0.1, "teleop: time the wrench takes to fade to zero on stale "
              "input or a solver fault, and back after recovery or a reset", "s", (0.0, 10.0),
              False),
    Parameter("executor_priority", 10, "teleop, node process: SCHED_FIFO priority of the "
              "executor thread (the answering path) where the OS grants it; 0 = normal "
              "scheduling", "-", (0, 99)),
    Parameter("max_stiffness_n_m", 2000.0, "teleop: bound on the local model's stiffness: "
              "the eigenvalues of dF/dx are clipped to [-this, 0]", "N/m", (0.0, 1e6)),
    Parameter("fe_update_max_poses", 2.0, "teleop: model time one FE update covers at most, "
              "in the client's pose intervals (the stamps' running mean gap); an FE slower "
              "than real time moves the blade to the newest pose in this time (the model is "
              "rate-independent) and stays about this many poses behind the hand", "-",
              (1.0, 1000.0)),
    # threading and rates
    Parameter("queue_capacity", 100, "exact: poses waiting for the solver before new ones "
              "are rejected (queue_full)", "-", (1, 100000)),
    Parameter("solver_threads", 0, "numba threads of the FE step; 0 = numba's default "
              "(one per core)", "-", (0, 256)),
    Parameter("marker_rate_hz", 20.0, f"rate of {MARKERS.name}; 0 = off", "Hz", (0.0, 100.0)),
    Parameter("diagnostics_rate_hz", 1.0, f"rate of {DIAGNOSTICS.name}", "Hz", (0.1, 100.0)),
    Parameter("expected_pose_rate_hz", 0.0, "input rate status: the expected pose rate, WARN "
              "outside it by more than pose_rate_tolerance; 0 = any rate", "Hz", (0.0, 1e5)),
    Parameter("pose_rate_tolerance", 0.1, "input rate status: accepted relative deviation "
              "from expected_pose_rate_hz", "-", (0.0, 1.0)),
    Parameter("pose_rate_window", 5, "input rate status: the rate is measured over this many "
              "diagnostics reports", "-", (1, 1000)),
    Parameter("stamp_min_delay_s", -1.0, "input stamps status: ERROR for a pose stamped more "
              "than -this in the future of the node's clock", "s", (-1e6, 0.0)),
    Parameter("stamp_max_delay_s", 5.0, "input stamps status: ERROR for a pose stamped more "
              "than this in the past of the node's clock", "s", (0.0, 1e6)),
    Parameter("marker_stress_min_pa", 1e3, "von Mises stress drawn blue (log scale)", "Pa",
              (1.0, 1e9)),
    Parameter("marker_stress_max_pa", 1e6, "von Mises stress drawn red (log scale)", "Pa",
              (1.0, 1e10)),
    # optional rerun recording of the node's state (needs rerun-sdk)
    Parameter("rerun_path", "", "write a rerun recording of the node's state (force, wrench, "
              "meshes at marker_rate_hz) to this .rrd file; '' = off (needs rerun-sdk)", "-",
              "a writable .rrd path, or '' (off)"),
    Parameter("rerun_spawn", False, "also stream the rerun recording to a viewer started now",
              "-", "true or false"),
)}

#: parameters declared once per name found in the node's parameter overrides; the name in
#: the pattern stands for a frame id
PATTERN_PARAMETERS = {p.name: p for p in (
    Parameter(FRAME_PARAMETER.format("<name>"), IDENTITY, "pose of frame <name> in frame_id: "
              "x y z, qx qy qz qw; a pose in <name> is transformed into frame_id (one "
              "parameter per frame; none by default)", "m, -", TRANSFORM),
)}

#: the parameters that carry the physics of a scenario (each sets one InsertionConfig field)
PHYSICS = {n: p for n, p in PARAMETERS.items() if p.field is not None}


def _get(data, path):
    for part in path.split("."):
        data = data[part] if isinstance(data, dict) else getattr(data, part)
    return data


def config_overrides(values):
    """{dotted InsertionConfig field: SI value} of the physics parameters in `values` (name ->
    node value) that are set; unset ones are left out. InputError for a value out of bounds."""
    out = {}
    for name, p in PHYSICS.items():
        if name in values:
            si = p.resolve(values[name])
            if si is not None:
                out[p.field] = si
    return out


def parameter_values(scenario):
    """{physics parameter name: node value (ROS-typed, node units)} of a scenario: an
    InsertionConfig or its plain dict as make-bags stores it. A field the scenario lacks (a
    bag of an older version) is left out: unset, the node takes the config files' value."""
    out = {}
    for name, p in PHYSICS.items():
        try:
            value = _get(scenario, p.field)
        except (KeyError, AttributeError, TypeError):
            continue
        out[name] = type(p.default)(p.from_si(value))
    return out


def node_arguments(values):
    """ROS arguments ``-p name:=value`` ... of a {parameter name: value} mapping."""
    args = []
    for name, value in values.items():
        text = repr(value) if isinstance(value, float) else str(value)
        args += ["-p", f"{name}:={text.lower() if isinstance(value, bool) else text}"]
    return args


# -- generated documentation ----------------------------------------------------------------
DOCS_BEGIN = "<!-- generated by `python -m corneal_cut_sim.interface`: edit interface.py -->"
DOCS_END = "<!-- end of generated part -->"


def _fmt(value):
    if isinstance(value, str):
        return f"`{value}`" if value else "`''`"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, (tuple, list)):
        return "`[" + ", ".join(f"{v:g}" for v in value) + "]`"
    return f"`{value:g}`"


def _bounds_text(p):
    b = p.bounds
    if b is None:
        return "any"
    if isinstance(b, str):
        return b
    if isinstance(b[0], str):
        return ", ".join(f"`{c}`" for c in b)
    return f"{b[0]:g} to {b[1]:g}"


def docs_markdown():
    """The generated part of msg_docs/README.md: the index of the node's topics and services
    and the table of its parameters."""
    lines = ["## Index", "", "| name | kind | type | QoS | file |", "|---|---|---|---|---|"]
    for t in NODE_TOPICS:
        qos = t.qos.words() if t.qos else "services default"
        lines.append(f"| `{t.name}` | {t.kind} | {t.type} | {qos} | [{t.doc}]({t.doc}) |")
    lines += ["", "## Parameters", "",
              f"Physics parameters (read-only) set the field of the scenario they name; left "
              f"at their sentinel ({UNSET} for numbers, {UNSET_SIGNED} for the exponents that "
              f"may be negative, `''` for text) they take the config files' value "
              f"(config/cornea_material.yaml, then config/calibration.yaml). Others marked "
              f"read-only are fixed at start-up; the rest can be changed at run time.", "",
              "| parameter | default | units | range | read-only | scenario field (SI) | "
              "meaning |", "|---|---|---|---|---|---|---|"]
    for p in (*PARAMETERS.values(), *PATTERN_PARAMETERS.values()):
        lines.append(f"| `{p.name}` | {_fmt(p.default)} | {p.units} | {_bounds_text(p)} | "
                     f"{'yes' if p.read_only else 'no'} | "
                     f"{f'`{p.field}`' if p.field else ''} | "
                     f"{p.description.replace('|', chr(92) + '|')} |")
    return "\n".join([DOCS_BEGIN, *lines, DOCS_END]) + "\n"


def parameter_file_yaml():
    """config/cutting_node.yaml: every parameter at its default, ROS 2 parameter-file format."""
    head = ["# Parameters of the corneal_cut_sim cutting node, ROS 2 parameter file format:",
            "#   cutting_node --ros-args --params-file config/cutting_node.yaml",
            "# Generated from corneal_cut_sim/interface.py (python -m corneal_cut_sim.interface);",
            "# msg_docs/README.md lists each parameter with its units and range. Physics at "
            f"{UNSET} ({UNSET_SIGNED} for signed exponents) / '':",
            "# the config files' value. use_sim_time is the standard ROS parameter (true for "
            "bag replay).",
            "/**:", "  ros__parameters:", "    use_sim_time: false"]
    body = []
    for p in PARAMETERS.values():
        v = p.default
        if isinstance(v, bool):
            text = str(v).lower()
        elif isinstance(v, str):
            text = v or '""'
        elif isinstance(v, tuple):
            text = "[" + ", ".join(repr(float(x)) for x in v) + "]"
        else:
            text = repr(v)
        units = "" if p.units == "-" else f" ({p.units})"
        body.append(f"{f'    {p.name}: {text}':<43} # {p.description}{units}")
    for p in PATTERN_PARAMETERS.values():
        example = p.name.replace("<name>", "base")
        body.append(f"    # {example}: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # {p.description}")
    return "\n".join(head + body) + "\n"


def _root():
    return Path(__file__).resolve().parent.parent


def generated_files(root=None):
    """{path: text} of every file (part) generated from this table."""
    root = Path(root) if root is not None else _root()
    readme = root / "msg_docs" / "README.md"
    text = readme.read_text()
    start, end = text.index(DOCS_BEGIN), text.index(DOCS_END) + len(DOCS_END) + 1
    return {readme: text[:start] + docs_markdown() + text[end:],
            root / "config" / "cutting_node.yaml": parameter_file_yaml()}


def main():
    for path, text in generated_files().items():
        path.write_text(text)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
