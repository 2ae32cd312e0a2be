"""make-bags: commanded trajectories, quaternions, bag contents, fixtures, and bags that cannot be
read (no ROS needed)."""
import shlex
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
import yaml

from corneal_cut_sim.bags.errors import BagError
from corneal_cut_sim.bags.reading import read_pose_bag
from corneal_cut_sim.bags.trajectory import commanded_insertion, matrix_to_quaternion, start_pose
from corneal_cut_sim.bags.writer import (CLOCK_TOPIC, POSE_TOPIC, AtomicBag, typestore,
                                         write_insertion_bag)
from corneal_cut_sim.cli import main
from corneal_cut_sim.config import load_insertion_config
from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.scenario.keratome import quaternion_to_matrix

FIXTURES = Path(__file__).parent / "fixtures"
#: the make-bags command lines of the committed fixtures (as in test/fixtures/README.md)
FIXTURE_COMMANDS = {
    "mcap/insertion_2mm_s": "make-bags --config {f}/scenario.yaml --velocities-mm-s 2 --rate-hz 200"
                            " --retract-mm-s 8 --storage mcap --out {out}",
    "sqlite3/insertion_1mm_s": "make-bags --config {f}/scenario.yaml --velocities-mm-s 1 --rate-hz 200"
                               " --retract-mm-s 8 --storage sqlite3 --out {out}",
}


def short_cfg(**kw):
    return load_insertion_config(None, travel_m=0.4e-3, hold_s=0.02, **kw)


# -- quaternions ---------------------------------------------------------------------------
def test_matrix_to_quaternion_round_trips():
    rng = np.random.default_rng(4)
    qs = list(rng.normal(size=(200, 4)))
    # the four branches of Shepperd's method: identity and half turns about x, y, z
    qs += [np.array(v, float) for v in ([0, 0, 0, 1], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0],
                                        [1, 1, 0, 1e-9], [0, 1, 1, 0])]
    for q in qs:
        q = q / np.linalg.norm(q)
        r = quaternion_to_matrix(q)
        q2 = matrix_to_quaternion(r)
        assert q2[3] >= 0 and abs(np.linalg.norm(q2) - 1) < 1e-12
        assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) < 1e-12  # q and -q: one rotation
        np.testing.assert_allclose(quaternion_to_matrix(q2), r, atol=1e-12)


def test_matrix_to_quaternion_refuses_non_rotations():
    for bad in (np.diag([1.0, 1.0, -1.0]), 2 * np.eye(3), np.full((3, 3), np.nan), np.eye(2)):
        with pytest.raises(FEInputError):
            matrix_to_quaternion(bad)


# -- the commanded insertion -----------------------------------------------------------------
@pytest.fixture(scope="module")
def insertion():
    from corneal_cut_sim.scenario.insertion import Insertion
    return Insertion(short_cfg(half=True))


def test_start_pose_is_that_of_simulate(insertion):
    tip0, axis, rotation = start_pose(insertion.cfg)
    np.testing.assert_array_equal(tip0, insertion.tip0)
    np.testing.assert_array_equal(axis, insertion.axis)
    np.testing.assert_array_equal(rotation, insertion.rotation)
    np.testing.assert_allclose(quaternion_to_matrix(matrix_to_quaternion(rotation)), rotation,
                               atol=1e-14)


def test_trajectory_starts_with_the_samples_of_simulate(insertion):
    cfg = insertion.cfg
    tr = commanded_insertion(cfg, retract_m_s=5e-3)
    n_move, n_hold = insertion.sample_counts()
    assert tr.n_simulate == n_move + n_hold + 1
    dt = 1.0 / cfg.sample_rate_hz
    for k in range(tr.n_simulate):
        assert tr.time_s[k] == k * dt
        np.testing.assert_array_equal(tr.tip_m[k], insertion.tip_at(k * dt))


def test_trajectory_phases():
    cfg = short_cfg(velocity_m_s=1e-3)
    tr = commanded_insertion(cfg, rate_hz=1000, retract_m_s=4e-3)
    s = tr.travel_m()
    dt = 1e-3
    np.testing.assert_allclose(np.diff(tr.time_s), dt, atol=1e-12)
    distance = cfg.approach_m + cfg.travel_m
    ph = tr.phase_end_s
    assert ph["approach"] == pytest.approx(0.2) and ph["insertion"] == pytest.approx(0.6)
    assert ph["hold"] == pytest.approx(0.62) and ph["retract"] == pytest.approx(0.62 + 0.15)
    ins = tr.time_s <= ph["insertion"] + 1e-12
    np.testing.assert_allclose(np.diff(s[ins]), 1e-3 * dt, rtol=1e-6)  # constant velocity
    hold = (tr.time_s >= ph["insertion"] - 1e-12) & (tr.time_s <= ph["hold"] + 1e-12)
    np.testing.assert_allclose(s[hold], distance, rtol=1e-12)
    ret = tr.time_s > ph["hold"] + 1e-12
    assert np.all(np.diff(s[ret]) <= 0) and np.abs(np.diff(s)).max() <= 4e-3 * dt * (1 + 1e-9)
    assert s[-1] == pytest.approx(0.0, abs=1e-12)  # back at the start pose
    # the tip moves along the blade's +x axis, the orientation is constant and unit
    off_axis = (tr.tip_m - tr.tip_m[0]) - np.outer(s, tr.axis)
    assert np.abs(off_axis).max() < 1e-15
    np.testing.assert_allclose(tr.rotation[:, 0], tr.axis)


def test_trajectory_bad_input():
    with pytest.raises(FEInputError, match="sample rate"):
        commanded_insertion(short_cfg(), rate_hz=0)
    with pytest.raises(FEInputError, match="retract"):
        commanded_insertion(short_cfg(), retract_m_s=-1)
    with pytest.raises(FEInputError, match="entry point"):
        commanded_insertion(short_cfg(entry_x_m=-20e-3))


# -- bags --------------------------------------------------------------------------------------
def _messages(path):
    """[(topic, bag timestamp, raw CDR)] of every message of a bag, in order."""
    from rosbags.rosbag2 import Reader
    with Reader(path) as r:
        return [(c.topic, t, bytes(d)) for c, t, d in r.messages()]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_contents(tmp_path, storage):
    cfg = short_cfg(velocity_m_s=2e-3)
    path, tr = write_insertion_bag(tmp_path / "b", cfg, rate_hz=500, storage=storage)
    msgs = _messages(path)
    assert [m[0] for m in msgs] == [CLOCK_TOPIC, POSE_TOPIC] * len(tr.time_s)  # clock first
    ts = typestore()
    stamps = tr.stamps_ns()
    for k in range(len(tr.time_s)):
        (_, tc, clock), (_, tp, pose) = msgs[2 * k], msgs[2 * k + 1]
        c = ts.deserialize_cdr(clock, "rosgraph_msgs/msg/Clock").clock
        p = ts.deserialize_cdr(pose, "geometry_msgs/msg/PoseStamped")
        assert tc == tp == stamps[k] == c.sec * 10**9 + c.nanosec
        assert p.header.stamp.sec * 10**9 + p.header.stamp.nanosec == stamps[k]
        assert p.header.frame_id == "eye"
        pos, q = p.pose.position, p.pose.orientation
        np.testing.assert_array_equal([pos.x, pos.y, pos.z], tr.tip_m[k])
        np.testing.assert_array_equal([q.x, q.y, q.z, q.w], tr.quaternion)
    bag = read_pose_bag(path)
    assert bag.storage == storage and len(bag) == len(tr.time_s)
    np.testing.assert_array_equal(bag.tip_m, tr.tip_m)
    # the stored scenario is a simulate config of the same InsertionConfig
    scen = bag.scenario()
    cfg_file = tmp_path / "scenario.yaml"
    cfg_file.write_text(yaml.safe_dump(scen))
    assert load_insertion_config(cfg_file) == cfg
    assert bag.trajectory_info()["samples_as_simulate"] == tr.n_simulate


def test_make_bags_one_per_velocity_and_no_overwrite(tmp_path, capsys):
    out = tmp_path / "bags"
    assert main(["make-bags", "--out", str(out), "--rate-hz", "100", "--travel-mm", "0.3",
                 "--hold-s", "0.01", "--storage", "sqlite3"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["insertion_1mm_s", "insertion_2mm_s"]
    b1, b2 = (read_pose_bag(out / n) for n in names)
    assert b1.storage == b2.storage == "sqlite3"
    assert len(b1) > len(b2) > 20  # the slower insertion takes longer
    before = _messages(out / "insertion_2mm_s")
    assert main(["make-bags", "--out", str(out), "--rate-hz", "50"]) == 2
    assert "exists already" in capsys.readouterr().err
    assert _messages(out / "insertion_2mm_s") == before  # nothing overwritten
    assert main(["make-bags", "--out", str(tmp_path / "x"), "--velocities-mm-s", "0"]) == 2
    assert main(["make-bags", "--out", str(tmp_path / "x"), "--rate-hz", "-1"]) == 2
    assert "--rate-hz" in capsys.readouterr().err


def test_interrupted_write_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError):
        with AtomicBag(tmp_path / "b", "mcap") as w:
            w.add_connection(CLOCK_TOPIC, "rosgraph_msgs/msg/Clock", typestore=typestore())
            raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", sorted(FIXTURE_COMMANDS))
def test_fixtures_regenerate_to_the_same_messages(tmp_path, name):
    out = tmp_path / "regen"
    cmd = FIXTURE_COMMANDS[name].format(f=FIXTURES, out=out)
    assert main(shlex.split(cmd)) == 0
    fixture = FIXTURES / name
    regen = out / Path(name).name
    # the poses follow the library's default eye geometry (the node's eye): when that changes,
    # regenerate the fixtures with the commands in test/fixtures/README.md
    assert _messages(regen) == _messages(fixture), (
        f"{name} no longer matches make-bags (library defaults changed?): regenerate it with "
        "the commands in test/fixtures/README.md")
    # the trajectory parameters too; the stored scenario records the library defaults of the
    # day (mass scaling, material), which may move on, so only its trajectory fields are compared
    new, old = read_pose_bag(regen), read_pose_bag(fixture)
    assert new.trajectory_info() == old.trajectory_info()
    keys = ("velocity_m_s", "approach_m", "travel_m", "hold_s", "entry_x_m", "angle_deg",
            "sample_rate_hz", "geometry")
    assert {k: new.scenario()[k] for k in keys} == {k: old.scenario()[k] for k in keys}
    assert read_pose_bag(fixture).storage == Path(name).parts[0]


# -- bags that cannot be replayed ---------------------------------------------------------------
def _clock_only_bag(path, storage="mcap"):
    from corneal_cut_sim.bags.writer import clock_cdr
    with AtomicBag(path, storage) as w:
        c = w.add_connection(CLOCK_TOPIC, "rosgraph_msgs/msg/Clock", typestore=typestore())
        for k in range(3):
            w.write(c, 10**9 * (k + 1), clock_cdr(10**9 * (k + 1)))
    return path


def test_bag_without_the_pose_topic(tmp_path):
    path = _clock_only_bag(tmp_path / "clock_only")
    with pytest.raises(BagError, match=r"has no topic /keratome/measured_cp.*'/clock'"):
        read_pose_bag(path)


def test_wrong_message_type_on_the_pose_topic(tmp_path):
    from corneal_cut_sim.bags.writer import clock_cdr
    with AtomicBag(tmp_path / "wrong", "sqlite3") as w:
        c = w.add_connection(POSE_TOPIC, "rosgraph_msgs/msg/Clock", typestore=typestore())
        w.write(c, 10**9, clock_cdr(10**9))
    with pytest.raises(BagError, match="holds rosgraph_msgs/msg/Clock, expected geometry_msgs"):
        read_pose_bag(tmp_path / "wrong")


def test_missing_bag(tmp_path):
    with pytest.raises(BagError, match="does not exist"):
        read_pose_bag(tmp_path / "nothing")


def _copy_fixture(tmp_path, name):
    dst = tmp_path / Path(name).name
    shutil.copytree(FIXTURES / name, dst)
    return dst


def test_truncated_mcap(tmp_path):
    """Cut inside its only chunk: nothing complete is left, the bag is refused; cut inside the
    summary: every message is there and is recovered, with a warning (test_bag_forms.py has the
    other crashed forms)."""
    bag = _copy_fixture(tmp_path, "mcap/insertion_2mm_s")
    f = next(bag.glob("*.mcap"))
    data = f.read_bytes()
    f.write_bytes(data[:int(0.5 * len(data))])
    with pytest.raises(BagError, match=r"insertion_2mm_s is truncated or corrupt.*no complete"):
        read_pose_bag(bag)
    f.write_bytes(data[:int(0.9 * len(data))])
    lines = []
    whole = read_pose_bag(FIXTURES / "mcap/insertion_2mm_s")
    assert read_pose_bag(bag, log=lines.append).cdr == whole.cdr
    assert any("insertion_2mm_s.mcap" in line and "110 messages" in line for line in lines)


def test_corrupt_sqlite3(tmp_path):
    bag = _copy_fixture(tmp_path, "sqlite3/insertion_1mm_s")
    f = next(bag.glob("*.db3"))
    data = bytearray(f.read_bytes())
    data[100:len(data) // 2] = b"\xff" * (len(data) // 2 - 100)
    f.write_bytes(bytes(data))
    with pytest.raises(BagError, match=r"insertion_1mm_s is truncated or corrupt"):
        read_pose_bag(bag)


def test_garbage_message_data(tmp_path):
    """A well-formed bag whose PoseStamped payloads are cut short."""
    bag = _copy_fixture(tmp_path, "sqlite3/insertion_1mm_s")
    f = next(bag.glob("*.db3"))
    with sqlite3.connect(f) as db:
        db.execute("UPDATE messages SET data = substr(data, 1, 12)")
    with pytest.raises(BagError, match=r"message 0 on /keratome/measured_cp is not a valid"):
        read_pose_bag(bag)


def test_missing_storage_file(tmp_path):
    bag = _copy_fixture(tmp_path, "mcap/insertion_2mm_s")
    next(bag.glob("*.mcap")).unlink()
    with pytest.raises(BagError, match="insertion_2mm_s"):
        read_pose_bag(bag)
