"""The messages of one topic of a rosbag2 bag, in whatever form `ros2 bag record` or a crashed
recorder left it.

* A bag folder with metadata.yaml (versions 4 to 9), one file or split into several, mcap or
  sqlite3, zstd-compressed per file or per message, or a bare .mcap / .db3 file: read by rosbags.
* A folder without metadata.yaml: the metadata is rebuilt from the data files, as
  ``ros2 bag reindex`` does (topics, types, QoS and counts from the files, custom_data from the
  copy of the metadata that rosbag2 and rosbags keep inside each file), in memory: the folder
  is not written to.
* An mcap whose summary or footer is missing or damaged (a recorder killed mid-file): read
  record by record with the ``mcap`` package; every complete message before the damage is
  recovered, an incomplete last chunk is lost.

What was rebuilt or recovered is said in :attr:`BagContents.notes` (one line each, naming the
file and the messages recovered). A bag of which nothing can be read raises BagError, naming
the file and the problem.
"""
import re
import shutil
import sqlite3
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from corneal_cut_sim.bags.errors import BagError
from corneal_cut_sim.bags.qos import from_rosbags

if sys.version_info >= (3, 14):
    from compression import zstd
else:  # the backport rosbags depends on
    from backports import zstd

#: data file suffixes of rosbag2 storages (".zstd" appended in file compression)
SUFFIXES = {".mcap": "mcap", ".db3": "sqlite3"}


@dataclass
class BagContents:
    """storage: 'mcap' or 'sqlite3'; types {topic: sorted [message types]}; qos {topic: [Qos]}
    (offered profiles, interface form); counts {topic: messages in the bag}; custom: the
    metadata's custom_data; messages [(msgtype, log ns, CDR bytes)] of the topic asked for, in
    bag order; notes: what was rebuilt or recovered."""

    storage: str
    types: dict = field(default_factory=dict)
    qos: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)
    custom: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    def add(self, topic, msgtype, qos_profiles=()):
        types = self.types.setdefault(topic, [])
        if msgtype not in types:
            types.append(msgtype)
            types.sort()
        if qos_profiles and topic not in self.qos:
            self.qos[topic] = [from_rosbags(q) for q in qos_profiles]
        self.counts.setdefault(topic, 0)


def read_topic(path, topic):
    """:class:`BagContents` of `topic` in the bag at `path` (a folder or a bare data file).
    Raises BagError if the bag does not exist or nothing of it can be read."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"bag {path} does not exist")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        return _reindexed(path, topic, "has no metadata.yaml")
    try:
        return _with_rosbags(path, topic)
    except BagError:
        raise
    except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds on a damaged bag
        problem = f"{type(exc).__name__}: {exc}"
    return _file_by_file(path, topic, problem)


def _storage_of_file(f):
    name = f.name[:-5] if f.name.endswith(".zstd") else f.name
    return SUFFIXES.get(Path(name).suffix)


def _with_rosbags(path, topic):
    from rosbags.rosbag2 import Reader
    with Reader(path) as reader:
        meta = getattr(reader.storage, "metadata", None)
        storage = _storage_of_file(path) if path.is_file() else _metadata(path).get(
            "storage_identifier")
        out = BagContents(str(storage or "mcap"), custom=dict(getattr(meta, "custom", None) or {}))
        for c in reader.connections:
            out.add(c.topic, c.msgtype, c.ext.offered_qos_profiles)
        for c in reader.connections:
            out.counts[c.topic] += c.msgcount
        conns = [c for c in reader.connections if c.topic == topic]
        if conns:
            out.messages = [(c.msgtype, int(t), bytes(d))
                            for c, t, d in reader.messages(connections=conns)]
    return out


def _metadata(folder):
    """The rosbag2_bagfile_information of folder/metadata.yaml ({} if unreadable)."""
    try:
        return yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    except Exception:  # noqa: BLE001 - rosbags reports a broken metadata file
        return {}


def _index(f):
    m = re.search(r"_(\d+)\.(mcap|db3)(\.zstd)?$", f.name)
    return (int(m.group(1)) if m else -1, f.name)


def _data_files(folder):
    """The data files of a folder in recording order (<bag>_0, <bag>_1, ...)."""
    return sorted((f for f in folder.iterdir() if f.is_file() and _storage_of_file(f)), key=_index)


def _summary(counts):
    return ", ".join(f"{t} ({n})" for t, n in sorted(counts.items()))


def _reindexed(folder, topic, why):
    """Rebuild the metadata of `folder` from its data files; why: what is wrong with its own."""
    files = _data_files(folder)
    if not files:
        raise BagError(f"bag {folder} {why} and no data file (*.mcap, *.db3, *.zstd): not a "
                       "rosbag2 bag")
    out = _merge(folder, files, topic, {})
    total = sum(out.counts.values())
    out.notes.insert(0, f"bag {folder} {why}: rebuilt from "
                        f"{', '.join(f.name for f in files)}: {total} messages on "
                        f"{_summary(out.counts) or 'no topic'}")
    return out


def _file_by_file(path, topic, problem):
    """Read a bag that rosbags refused (`problem`) file by file, recovering what can be read."""
    meta = _metadata(path) if path.is_dir() else {}
    if path.is_dir() and not meta:
        return _reindexed(path, topic, f"has a metadata.yaml that cannot be read ({problem})")
    if path.is_dir():
        listed = [path / Path(p).name for p in meta.get("relative_file_paths") or []]
        files = [f for f in listed if f.is_file()] or _data_files(path)
        missing = [f.name for f in listed if not f.is_file()]
    else:
        files, missing = [path], []
    if not files:
        raise BagError(f"bag {path} is incomplete: its data files {missing} are missing "
                       f"({problem})")
    out = _merge(path, files, topic, meta)
    if missing:
        out.notes.append(f"bag {path}: data files {', '.join(missing)} are missing; read the "
                         "others")
    expected = meta.get("message_count")
    if expected is not None:
        got = sum(out.counts.values())
        out.notes.append(f"bag {path}: {got} of the {expected} messages its metadata lists "
                         f"recovered ({problem})")
    elif not out.notes:
        out.notes.append(f"bag {path}: read record by record ({problem})")
    return out


def _merge(bag, files, topic, meta):
    """Read each file, merge in order; meta: the bag's metadata ({} if none)."""
    storage = meta.get("storage_identifier") or _storage_of_file(files[0])
    out = BagContents(str(storage), custom=dict(meta.get("custom_data") or {}))
    mode = str(meta.get("compression_mode") or "").lower()
    with tempfile.TemporaryDirectory(prefix="bag-read-") as tmp:
        for f in files:
            try:
                embedded = _read_file(f, topic, out, mode, Path(tmp))
            except BagError as exc:
                raise BagError(f"bag {bag} is truncated or corrupt and cannot be read: "
                               f"{exc}") from exc
            except Exception as exc:  # noqa: BLE001 - a damaged file
                raise BagError(f"bag {bag} is truncated or corrupt and cannot be read: file "
                               f"{f.name}: {type(exc).__name__}: {exc}") from exc
            if not meta and embedded:
                out.custom = out.custom or dict(embedded.get("custom_data") or {})
                mode = mode or str(embedded.get("compression_mode") or "").lower()
    if mode == "message":
        out.messages = [(t, ns, zstd.decompress(d)) for t, ns, d in out.messages]
    out.messages.sort(key=lambda m: m[1])
    return out


def _read_file(f, topic, out, mode, tmp):
    """Add the topics and `topic`'s messages of data file f to out; returns the metadata stored
    inside the file (dict or None)."""
    if f.name.endswith(".zstd"):
        plain = tmp / f.name[:-5]
        with f.open("rb") as src, zstd.open(src, "rb") as inp, plain.open("wb") as dst:
            shutil.copyfileobj(inp, dst)
        f = plain
    if f.suffix == ".mcap":
        return _read_mcap(f, topic, out)
    return _read_db3(f, topic, out)


def _read_db3(f, topic, out):
    from rosbags.rosbag2 import Reader
    with Reader(f) as reader:
        for c in reader.connections:
            out.add(c.topic, c.msgtype, c.ext.offered_qos_profiles)
            out.counts[c.topic] += c.msgcount
        conns = [c for c in reader.connections if c.topic == topic]
        if conns:
            out.messages += [(c.msgtype, int(t), bytes(d))
                             for c, t, d in reader.messages(connections=conns)]
    with sqlite3.connect(f"file:{f}?mode=ro", uri=True) as db:
        try:
            row = db.execute("SELECT metadata FROM metadata ORDER BY id DESC LIMIT 1").fetchone()
        except sqlite3.Error:  # an older schema without the table
            row = None
    return yaml.safe_load(row[0]) if row and row[0] else None


def _read_mcap(f, topic, out):
    """Stream the records of an mcap; stops at a truncated or damaged record and says so."""
    try:
        from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema
        from mcap.stream_reader import StreamReader
    except ImportError as exc:
        raise BagError(f"reading {f.name} record by record needs the mcap package "
                       "(pip install 'mcap>=1.6')") from exc
    from rosbags.rosbag2.metadata import parse_qos
    schemas, channels, embedded = {}, {}, None
    counts, problem, footer, data_end = {}, None, False, False
    size = f.stat().st_size
    with f.open("rb") as fh:
        try:
            for rec in StreamReader(fh, validate_crcs=True).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    msgtype = schemas.get(rec.schema_id, "")
                    channels[rec.id] = (rec.topic, msgtype)
                    out.add(rec.topic, msgtype,
                            parse_qos(rec.metadata.get("offered_qos_profiles") or []))
                elif isinstance(rec, Message):
                    t, msgtype = channels[rec.channel_id]
                    counts[t] = counts.get(t, 0) + 1
                    if t == topic:
                        out.messages.append((msgtype, int(rec.log_time), bytes(rec.data)))
                elif isinstance(rec, Metadata) and rec.name == "rosbag2":
                    text = rec.metadata.get("serialized_metadata")
                    embedded = yaml.safe_load(text) if text else None
                elif isinstance(rec, DataEnd):
                    data_end = True
                elif isinstance(rec, Footer):
                    footer = True
        except Exception as exc:  # noqa: BLE001 - where the recording stopped
            problem = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    for t, n in counts.items():
        out.counts[t] = out.counts.get(t, 0) + n
    total = sum(counts.values())
    if problem is not None or not footer:
        if not total:
            raise BagError(f"file {f.name} ({size} bytes) holds no complete message "
                           f"({problem or 'no footer'})")
        if data_end:
            out.notes.append(f"file {f.name} has a damaged or missing summary or footer: all "
                             f"{total} messages of its data section recovered, {_summary(counts)}")
        else:
            out.notes.append(f"file {f.name} ends without its summary and footer (a recording "
                             f"that was stopped abruptly): recovered {total} complete messages, "
                             f"{_summary(counts)}; whatever followed the last complete chunk is "
                             "lost")
    return embedded
