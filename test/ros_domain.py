"""A DDS domain id for this test process that no other live process on this machine holds:
one lock file per id under the temp folder, flock-ed for the life of the process (the kernel
releases it when the process ends, however it ends)."""
import fcntl
import os
import tempfile
from pathlib import Path

#: ids tried in order: 1-101 (ports clear of Linux's ephemeral range; 0, the default domain,
#: left to interactive ROS use), then 102-232 (the largest id with valid ports)
DOMAIN_IDS = tuple(range(1, 102)) + tuple(range(102, 233))
LOCK_DIR = Path(tempfile.gettempdir()) / "corneal_cut_sim_ros_domains"


def claim_domain_id(lock_dir=LOCK_DIR, ids=DOMAIN_IDS):
    """(domain id, open lock file): the first id in ``ids`` whose lock nobody holds, locked
    until the file is closed or the process ends. Keep the file object alive. RuntimeError if
    every id is held."""
    lock_dir = Path(lock_dir)
    lock_dir.mkdir(parents=True, exist_ok=True)
    for d in ids:
        try:
            f = open(lock_dir / f"domain_{d}.lock", "a")
        except OSError:  # another user's lock file: treat the id as taken
            continue
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        f.truncate(0)
        f.write(f"{os.getpid()}\n")
        f.flush()
        return d, f
    raise RuntimeError(f"every DDS domain id in {ids[0]}-{ids[-1]} is held by a live process "
                       f"(locks in {lock_dir})")
