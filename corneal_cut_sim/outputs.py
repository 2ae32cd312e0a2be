"""Output paths of the commands: one rule for all, applied before any work starts.

* The parent folders of an output are created.
* The folder an output goes to must be writable: a probe file is made and removed there, so a
  read-only or full file system is found before a long run, not after it.
* An existing run is never overwritten: an output file or bag that exists already, or a folder
  holding entries of the kind a command would write, is refused with
  :class:`~corneal_cut_sim.errors.OutputPathError` naming the path. There is no option to
  force it: remove the old output or choose another path. The one file a command replaces is
  the bundled ``config/calibration.yaml`` that ``calibrate`` refits when given no ``--out``
  (``replace=True``); its earlier values are in version control.

Writing itself goes through :func:`writing`, which turns an ``OSError`` (a full disk) into the
same error, naming the path.
"""
import contextlib
import os
import tempfile
from pathlib import Path

from corneal_cut_sim.errors import OutputPathError


def _writable_folder(folder, path, option):
    """Create folder (and its parents) and check that a file can be made in it."""
    label = f"{option} {path}" if option else str(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputPathError(f"cannot write {label}: {folder} is not a folder") from None
    except OSError as exc:
        raise OutputPathError(f"cannot write {label}: cannot create the folder {folder}: "
                              f"{exc.strerror or exc}") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputPathError(f"cannot write {label}: folder {folder} is not writable: "
                              f"{exc.strerror or exc}") from None


def claim_file(path, option="", replace=False):
    """An output file or bag folder that the command will create: its parents are created and
    checked writable; an existing `path` is refused unless replace (then it must be a file).
    option: the command-line option that named it, for the message. Returns the Path."""
    path = Path(path)
    label = f"{option} {path}" if option else str(path)
    if path.exists() or path.is_symlink():
        if not replace or path.is_dir():
            raise OutputPathError(f"{label} exists already; remove it or choose another path")
    _writable_folder(path.parent, path, option)
    return path


def claim_folder(folder, option="", patterns=("*",)):
    """A folder that the command fills: created with its parents and checked writable; refused
    if it holds an entry matching one of the glob `patterns` (default ``*``: it must be new or
    empty). Returns the Path."""
    folder = Path(folder)
    label = f"{option} {folder}" if option else str(folder)
    if folder.is_dir():
        taken = sorted({p.name for pat in patterns for p in folder.glob(pat)})
        if taken:
            more = f" (and {len(taken) - 1} more)" if len(taken) > 1 else ""
            raise OutputPathError(f"{label} holds an earlier run ({folder / taken[0]} exists "
                                  f"already{more}); remove it or choose another folder")
    _writable_folder(folder, folder, option)
    return folder


@contextlib.contextmanager
def writing(path):
    """Turn an OSError raised while writing `path` into an OutputPathError naming it."""
    try:
        yield
    except OSError as exc:
        raise OutputPathError(f"cannot write {path}: {exc.strerror or exc}") from exc
