"""Bags as `ros2 bag record` and a crashed recorder leave them: the layout make-bags writes,
split bags, recovery of crashed recordings, zstd compression, metadata versions 4 to 8, and the
replay harness's playback timing (no ROS, no FE)."""
import shutil
import sqlite3
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from corneal_cut_sim.bags.errors import BagError
from corneal_cut_sim.bags.reading import read_pose_bag
from corneal_cut_sim.bags.writer import (CLOCK_TOPIC, CLOCK_TYPE, POSE_TOPIC, POSE_TYPE,
                                         AtomicBag, add_topic, clock_cdr, pose_cdr,
                                         storage_plugin, typestore, write_insertion_bag)
from corneal_cut_sim.config import load_insertion_config
from corneal_cut_sim.interface import CLOCK, POSE, Qos

FIXTURES = Path(__file__).parent / "fixtures"
SUFFIX = {"mcap": ".mcap", "sqlite3": ".db3"}


def short_cfg():
    return load_insertion_config(FIXTURES / "scenario.yaml")


def _meta(bag):
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def _embedded(data_file):
    """The metadata rosbags / rosbag2 store inside a data file."""
    if data_file.suffix == ".db3":
        with sqlite3.connect(data_file) as db:
            return yaml.safe_load(db.execute("SELECT metadata FROM metadata").fetchone()[0])
    from mcap.reader import make_reader
    with data_file.open("rb") as fh:
        for m in make_reader(fh).iter_metadata():
            if m.name == "rosbag2":
                return yaml.safe_load(m.metadata["serialized_metadata"])
    return None


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A make-bags bag (mcap) and its poses, the reference of the other forms."""
    path, _tr = write_insertion_bag(tmp_path_factory.mktemp("ref") / "ref", short_cfg(),
                                    rate_hz=200)
    return read_pose_bag(path)


def _same_poses(bag, ref, n=None):
    n = len(ref) if n is None else n
    assert len(bag) == n
    np.testing.assert_array_equal(bag.log_ns, ref.log_ns[:n])
    np.testing.assert_array_equal(bag.tip_m, ref.tip_m[:n])
    assert bag.cdr == ref.cdr[:n]


# -- writing ------------------------------------------------------------------------------------
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_written_layout_is_that_of_rosbag2(tmp_path, storage):
    path, tr = write_insertion_bag(tmp_path / "ins", short_cfg(), rate_hz=200, storage=storage)
    data_name = "ins_0" + SUFFIX[storage]
    assert sorted(p.name for p in path.iterdir()) == sorted([data_name, "metadata.yaml"])
    meta = _meta(path)
    assert meta["version"] == 9 and meta["ros_distro"] == "jazzy"
    assert meta["relative_file_paths"] == [data_name]
    assert [f["path"] for f in meta["files"]] == [data_name]
    inside = _embedded(path / data_name)
    assert inside["ros_distro"] == "jazzy" and inside["relative_file_paths"] == [data_name]
    offered = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
               for t in meta["topics_with_message_count"]}
    for topic in (CLOCK, POSE):
        (q,) = offered[topic.name]
        assert (q["reliability"], q["depth"], q["durability"], q["history"]) == (
            topic.qos.reliability, topic.qos.depth, topic.qos.durability, "keep_last")
    bag = read_pose_bag(path)
    assert bag.qos == {CLOCK.name: [CLOCK.qos], POSE.name: [POSE.qos]}
    assert len(bag) == len(tr.time_s) and bag.notes == []


def test_old_layout_fixtures_still_read():
    """The committed fixtures keep the earlier layout (<bag>/<bag>.mcap, ros_distro rosbags)."""
    for name, n in (("mcap/insertion_2mm_s", 55), ("sqlite3/insertion_1mm_s", 95)):
        bag = read_pose_bag(FIXTURES / name)
        assert len(bag) == n and bag.notes == [] and bag.qos == {}
        assert bag.trajectory_info()["samples"] == n


# -- split bags ----------------------------------------------------------------------------------
def _split_bag(folder, storage, parts, name="split"):
    """A bag of the reference's messages (clock + pose) split into `parts` files
    <name>_0 .. <name>_{parts-1} with one metadata.yaml, as rosbag2 splits (--max-bag-size)."""
    from rosbags.rosbag2 import Writer
    ts = typestore()
    bag = folder / name
    bag.mkdir()
    n = 30
    stamps = [10**10 + k * 10**7 for k in range(n)]
    chunks = np.array_split(np.arange(n), parts)
    metas = []
    for i, idx in enumerate(chunks):
        tmp = folder / f"{name}_{i}"
        with Writer(tmp, version=9, storage_plugin=storage_plugin(storage)) as w:
            c = w.add_connection(CLOCK_TOPIC, CLOCK_TYPE, typestore=ts)
            p = w.add_connection(POSE_TOPIC, POSE_TYPE, typestore=ts)
            for k in idx:
                w.write(c, stamps[k], clock_cdr(stamps[k]))
                w.write(p, stamps[k], pose_cdr(stamps[k], (1e-4 * k, 0, 0), (0, 0, 0, 1)))
        metas.append(_meta(tmp))
        f = next(x for x in tmp.iterdir() if x.name != "metadata.yaml")
        f.rename(bag / f.name)
        shutil.rmtree(tmp)
    info = metas[0]
    info["relative_file_paths"] = [m["relative_file_paths"][0] for m in metas]
    info["files"] = [m["files"][0] for m in metas]
    info["message_count"] = 2 * n
    info["duration"] = {"nanoseconds": stamps[-1] - stamps[0]}
    for t in info["topics_with_message_count"]:
        t["message_count"] = n
    (bag / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}))
    return bag, stamps


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_split_bag(tmp_path, storage):
    bag, stamps = _split_bag(tmp_path, storage, 3)
    assert len(list(bag.glob("split_*" + SUFFIX[storage]))) == 3
    poses = read_pose_bag(bag)
    np.testing.assert_array_equal(poses.log_ns, stamps)
    np.testing.assert_allclose(poses.tip_m[:, 0], 1e-4 * np.arange(len(stamps)))
    assert poses.notes == []
    (bag / "metadata.yaml").unlink()  # and rebuilt from its three files, in their order
    lines = []
    rebuilt = read_pose_bag(bag, log=lines.append)
    np.testing.assert_array_equal(rebuilt.log_ns, stamps)
    assert len(lines) == 1 and "split_0" in lines[0] and "split_2" in lines[0]


def test_split_bag_with_a_missing_file(tmp_path):
    bag, stamps = _split_bag(tmp_path, "mcap", 3)
    (bag / "split_1.mcap").unlink()
    lines = []
    poses = read_pose_bag(bag, log=lines.append)
    kept = stamps[:10] + stamps[20:]
    np.testing.assert_array_equal(poses.log_ns, kept)
    assert any("split_1.mcap are missing" in line for line in lines)
    assert any("40 of the 60 messages" in line for line in lines)


# -- crashed recordings --------------------------------------------------------------------------
def _summary_start(mcap_file):
    """Offset of the summary section (what a recorder writes only when it closes the file)."""
    import struct
    data = mcap_file.read_bytes()
    footer = data[-37:]
    assert footer[0] == 0x02
    return struct.unpack_from("<Q", footer, 9)[0]


def _crashed(tmp_path, reference, cut, keep_metadata=False):
    bag = tmp_path / "crashed"
    shutil.copytree(reference.path, bag)
    f = next(bag.glob("*.mcap"))
    data = f.read_bytes()
    f.write_bytes(data[:cut(f, data)])
    if not keep_metadata:
        (bag / "metadata.yaml").unlink()
    return bag, f


@pytest.mark.parametrize("cut", [lambda f, d: _summary_start(f),
                                 lambda f, d: _summary_start(f) - 3],
                         ids=["at the summary", "inside the data end"])
def test_mcap_without_summary_or_footer_is_recovered(tmp_path, reference, cut):
    """What a killed recorder leaves: no summary, no footer, no metadata.yaml."""
    bag, f = _crashed(tmp_path, reference, cut)
    lines = []
    poses = read_pose_bag(bag, log=lines.append)
    _same_poses(poses, reference)
    assert poses.scenario() == reference.scenario()  # from the metadata inside the file
    assert poses.qos == reference.qos
    n = len(reference)
    assert any(f.name in line and f"{2 * n} " in line and f"{POSE_TOPIC} ({n})" in line
               for line in lines), lines
    assert any("no metadata.yaml" in line for line in lines)


def test_mcap_without_footer_but_with_metadata_yaml(tmp_path, reference):
    bag, f = _crashed(tmp_path, reference, lambda f, d: _summary_start(f), keep_metadata=True)
    lines = []
    _same_poses(read_pose_bag(bag, log=lines.append), reference)
    n = len(reference)
    assert any(f"{2 * n} of the {2 * n} messages" in line for line in lines), lines


def _unfinished_mcap(path, n, chunk_size, tear_bytes=0):
    """An mcap written chunk by chunk by the mcap library and never finished (the process was
    killed): header, schemas, channels and the chunks flushed so far; tear_bytes cut off the
    end of the last flushed chunk. Returns the stamps of the poses written."""
    from mcap.writer import CompressionType, Writer
    ts = typestore()
    stamps = [10**10 + k * 10**6 for k in range(n)]
    with path.open("wb") as fh:
        w = Writer(fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="killed recorder")
        msgdef, _ = ts.generate_msgdef(POSE_TYPE, ros_version=2)
        sid = w.register_schema(POSE_TYPE, "ros2msg", msgdef.encode())
        cid = w.register_channel(POSE_TOPIC, "cdr", sid, {"offered_qos_profiles": ""})
        for k, s in enumerate(stamps):
            w.add_message(cid, s, pose_cdr(s, (1e-5 * k, 0, 0), (0, 0, 0, 1)), s, k)
        fh.flush()
    if tear_bytes:
        path.write_bytes(path.read_bytes()[:-tear_bytes])
    return stamps


@pytest.mark.parametrize("tear_bytes", [0, 40])
def test_killed_recorder_keeps_its_complete_chunks(tmp_path, tear_bytes):
    bag = tmp_path / "rec"
    bag.mkdir()
    stamps = _unfinished_mcap(bag / "rec_0.mcap", 400, chunk_size=4000, tear_bytes=tear_bytes)
    lines = []
    poses = read_pose_bag(bag, log=lines.append)
    k = len(poses)
    assert 0 < k < len(stamps)  # the last chunk was never flushed, or torn
    np.testing.assert_array_equal(poses.log_ns, stamps[:k])
    np.testing.assert_allclose(poses.tip_m[:, 0], 1e-5 * np.arange(k))
    assert any("rec_0.mcap ends without its summary and footer" in line
               and f"recovered {k} complete messages" in line for line in lines), lines
    # a bare file too
    assert len(read_pose_bag(bag / "rec_0.mcap", log=lambda _t: None)) == k


UNREADABLE = r"crashed is truncated or corrupt.*ref_0\.mcap .*holds no complete message"


def test_unreadable_recordings_are_refused(tmp_path, reference):
    bag, f = _crashed(tmp_path, reference, lambda f, d: 200)  # inside the only chunk
    with pytest.raises(BagError, match=UNREADABLE):
        read_pose_bag(bag)
    f.write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError, match=UNREADABLE):
        read_pose_bag(bag)
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("x")
    with pytest.raises(BagError, match="no metadata.yaml and no data file"):
        read_pose_bag(empty)


def test_unreadable_metadata_yaml_is_rebuilt(tmp_path, reference):
    bag = tmp_path / "m"
    shutil.copytree(reference.path, bag)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed")
    lines = []
    _same_poses(read_pose_bag(bag, log=lines.append), reference)
    assert len(lines) == 1 and "metadata.yaml that cannot be read" in lines[0]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_without_metadata_yaml_is_rebuilt(tmp_path, reference, storage):
    path, _ = write_insertion_bag(tmp_path / "b", short_cfg(), rate_hz=200, storage=storage)
    (path / "metadata.yaml").unlink()
    lines = []
    poses = read_pose_bag(path, log=lines.append)
    _same_poses(poses, reference)
    assert poses.storage == storage and poses.scenario() == reference.scenario()
    assert poses.qos == reference.qos
    n = len(reference)
    assert lines == [f"bag {path} has no metadata.yaml: rebuilt from b_0{SUFFIX[storage]}: "
                     f"{2 * n} messages on {CLOCK_TOPIC} ({n}), {POSE_TOPIC} ({n})"]


# -- compression --------------------------------------------------------------------------------
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("mode", ["file", "message"])
def test_zstd_compressed_bags(tmp_path, reference, storage, mode):
    path, _ = write_insertion_bag(tmp_path / "z", short_cfg(), rate_hz=200, storage=storage,
                                  compression=mode)
    meta = _meta(path)
    assert (meta["compression_mode"], meta["compression_format"]) == (mode, "zstd")
    data = next(p for p in path.iterdir() if p.name != "metadata.yaml")
    assert data.name == "z_0" + SUFFIX[storage] + (".zstd" if mode == "file" else "")
    poses = read_pose_bag(path)
    _same_poses(poses, reference)
    assert poses.notes == []
    (path / "metadata.yaml").unlink()  # the mode is then read from the file itself
    _same_poses(read_pose_bag(path, log=lambda _t: None), reference)


def test_make_bags_compression_option(tmp_path):
    from corneal_cut_sim.cli import main
    assert main(["make-bags", "--out", str(tmp_path), "--velocities-mm-s", "2", "--rate-hz",
                 "100", "--travel-mm", "0.3", "--hold-s", "0.01", "--compression", "message"]) == 0
    assert _meta(tmp_path / "insertion_2mm_s")["compression_mode"] == "message"
    with pytest.raises(BagError, match="compression must be one of"):
        AtomicBag(tmp_path / "x", "mcap", "lz4")


# -- older metadata ------------------------------------------------------------------------------
@pytest.mark.parametrize("version", [4, 5, 6, 7, 8])
def test_metadata_versions(version):
    bag = FIXTURES / "versions" / f"v{version}"
    meta = _meta(bag)
    assert meta["version"] == version
    assert isinstance(meta["topics_with_message_count"][0]["topic_metadata"]
                      ["offered_qos_profiles"], str)  # QoS as a YAML string before v9
    poses = read_pose_bag(bag)
    assert poses.notes == [] and poses.storage == meta["storage_identifier"]
    np.testing.assert_array_equal(poses.log_ns, 1_700_000_000_000_000_000 + 10**8 * np.arange(4))
    np.testing.assert_allclose(poses.tip_m[:, 2], 0.012 - 1e-4 * np.arange(4))
    # rmw enum numbers: reliability 2 = best effort, durability 2 = volatile; depth 0 as offered
    assert poses.qos[POSE_TOPIC] == [Qos("best_effort", 0, "volatile")]
    assert poses.qos[CLOCK_TOPIC] == [Qos("reliable", 0, "volatile")]
    assert poses.custom == ({"recorded_by": f"metadata version {version} fixture"}
                            if version >= 6 else {})


# -- playback timing -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def timing_bag(tmp_path_factory):
    """6 poses at 5 Hz (1 s): steps long enough that a loaded machine's scheduling jitter stays
    well inside 30 % of them."""
    path = tmp_path_factory.mktemp("timing") / "t"
    with AtomicBag(path, "mcap") as w:
        c = add_topic(w, POSE_TOPIC, POSE_TYPE)
        for k in range(6):
            s = 10**10 + k * 2 * 10**8
            w.write(c, s, pose_cdr(s, (0, 0, 0), (0, 0, 0, 1)))
    return read_pose_bag(path)


class _Hook:
    """Stands in for the harness's rclpy node: records the wall time of what is published."""

    def __init__(self):
        self.clock = []   # (wall s, clock ns)
        self.poses = 0

    def publish_clock(self, ns):
        self.clock.append((time.monotonic(), int(ns)))

    def publish_pose(self, _data):
        self.poses += 1


@pytest.mark.parametrize("rate", [2.0, 0.5])
def test_playback_timing(timing_bag, rate):
    """rosbag2's criteria: at rate 2 the elapsed wall time lies in [0.5, 1] x the bag's
    duration, at 0.5 it exceeds 2 x; each /clock step within 30 % of its nominal wall time."""
    from corneal_cut_sim.bags.replay import _send_real_time
    bag = timing_bag
    hook, result = _Hook(), SimpleNamespace()
    t0 = time.monotonic()
    _send_real_time(hook, SimpleNamespace(alive=lambda: True), bag, result, rate)
    elapsed = hook.clock[-1][0] - t0
    span = (bag.log_ns[-1] - bag.log_ns[0]) * 1e-9
    assert hook.poses == len(bag) == len(hook.clock)
    if rate > 1:
        assert 0.5 * span <= elapsed <= span
    else:
        assert elapsed > 2 * span
    wall = np.diff([w for w, _ in hook.clock])
    clock = np.diff([c for _, c in hook.clock])
    np.testing.assert_array_equal(clock, np.diff(bag.log_ns))  # /clock steps as in the bag
    nominal = clock * 1e-9 / rate
    assert np.all(np.abs(wall - nominal) <= 0.3 * nominal), (wall, nominal)
