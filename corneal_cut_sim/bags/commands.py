"""The `make-bags` and `replay` subcommands (argparse setup and handlers), hooked into
:mod:`corneal_cut_sim.cli` by :func:`add_subcommands`."""
from corneal_cut_sim.errors import InputError


def cmd_make_bags(args):
    from corneal_cut_sim import outputs
    from corneal_cut_sim.bags.writer import bag_name, make_bags
    from corneal_cut_sim.config import load_insertion_config
    from corneal_cut_sim.units import mm_s_to_m_s, mm_to_m
    velocities = args.velocities_mm_s
    if not velocities or not all(v > 0 for v in velocities):
        raise InputError(f"--velocities-mm-s must be positive, got {velocities}")
    if not args.rate_hz > 0:
        raise InputError(f"--rate-hz must be positive, got {args.rate_hz}")
    cfg = load_insertion_config(
        args.config, travel_m=None if args.travel_mm is None else mm_to_m(args.travel_mm),
        hold_s=args.hold_s)
    retract = None if args.retract_mm_s is None else mm_s_to_m_s(args.retract_mm_s)
    velocities_m_s = [mm_s_to_m_s(v) for v in velocities]
    outputs.claim_folder(args.out, "--out", patterns=[bag_name(v) for v in velocities_m_s])
    with outputs.writing(args.out):
        paths = make_bags(args.out, cfg, velocities_m_s, rate_hz=args.rate_hz,
                          storage=args.storage, retract_m_s=retract,
                          compression=args.compression)
    for p in paths:
        print(f"wrote {p}")
    return 0


def cmd_replay(args):
    from corneal_cut_sim.bags import replay
    return replay.main(args)


def add_subcommands(sub):
    """Add `make-bags` and `replay` to the CLI's subparsers."""
    from corneal_cut_sim.cli import number_list
    from corneal_cut_sim.scenario.insertion import InsertionConfig
    from corneal_cut_sim.units import m_to_mm
    lib = InsertionConfig()  # the library defaults, the scenario's unless --config sets them
    mb = sub.add_parser("make-bags", help="rosbag2 bags of commanded insertions at 1 and 2 mm/s",
                        description="One rosbag2 bag per insertion speed of the commanded "
                        "keratome pose (approach, insertion, hold, retract) with /clock, and the "
                        "whole scenario in the bag's metadata, for `replay` (no ROS needed).")
    mb.add_argument("--out", required=True,
                    help="folder for the bags, one per velocity (created; a bag of the same "
                         "name must not exist)")
    mb.add_argument("--rate-hz", type=float, default=1000.0, help="pose rate (Hz)")
    mb.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                    help="rosbag2 storage")
    mb.add_argument("--compression", choices=("none", "file", "message"), default="none",
                    help="zstd compression of the data file, or of each message")
    mb.add_argument("--config", default=None,
                    help="scenario YAML (SI units), as for simulate; sets the geometry, travel, hold")
    mb.add_argument("--velocities-mm-s", type=number_list(), default="1,2",
                    help="insertion speeds (mm/s), comma-separated, one bag each")
    mb.add_argument("--travel-mm", type=float, default=None,
                    help="insertion depth after first contact (mm; default: the scenario's, as "
                         f"for simulate: {m_to_mm(lib.travel_m):g} mm unless --config sets it)")
    mb.add_argument("--hold-s", type=float, default=None,
                    help=f"hold before retracting (s; default: the scenario's, {lib.hold_s:g} s "
                         "unless --config sets it)")
    mb.add_argument("--retract-mm-s", type=float, default=None,
                    help="retract speed (mm/s; default the insertion speed)")
    mb.set_defaults(func=cmd_make_bags)
    rp = sub.add_parser("replay", help="replay a bag through the node over DDS and record its answer",
                        description="Publishes a bag's keratome poses through the cutting node "
                        "over DDS (the node in a separate process by default) and records what "
                        "it answers (wrenches, markers, diagnostics) into a new bag; prints a "
                        "summary of the force curve. If the node fails midway, what was "
                        "recorded is still written, marked partial.")
    rp.add_argument("bag", help="input bag (rosbag2 folder, mcap or sqlite3)")
    rp.add_argument("--out", required=True,
                    help="output bag (must not exist; its folder is created)")
    speed = rp.add_mutually_exclusive_group()
    speed.add_argument("--rate", type=float, default=1.0, help="replay speed, 1.0 = real time")
    speed.add_argument("--fast", action="store_true",
                       help="send each pose once the wrench of the previous one has arrived")
    rp.add_argument("--csv", default=None,
                    help="also write the CSV of simulate (must not exist)")
    rp.add_argument("--in-process", action="store_true",
                    help="run the node in this process instead of a separate one")
    rp.add_argument("--storage", choices=("mcap", "sqlite3"), default=None,
                    help="storage of the output bag (default: that of the input)")
    rp.add_argument("--node-arg", action="append", default=[],
                    help="extra argument for the node process (repeatable), e.g. "
                         "--node-arg=--ros-args --node-arg=-p --node-arg=iop_mmhg:=18.0")
    rp.add_argument("--bag-scenario", action="store_true",
                    help="start the node with the physics stored in the bag by make-bags (every "
                         "physics parameter: IOP, mesh, material, geometry, keratome, mass "
                         "scaling, damping, contact; default: the node's own parameters)")
    rp.add_argument("--timeout-s", type=float, default=120.0,
                    help="give up when the node answers nothing for this long (s)")
    from corneal_cut_sim.recording import add_cli_args as add_rerun_args
    add_rerun_args(rp)  # --rerun FILE.rrd, --spawn, --rerun-mesh-hz (built from what arrived)
    rp.set_defaults(func=cmd_replay)
