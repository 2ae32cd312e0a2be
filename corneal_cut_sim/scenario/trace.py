"""One insertion's sampled record, by name: the trace that `simulate` writes as CSV, a replay
rebuilds from the node's wrenches, and the recording, validation, calibration, figures and
features read.

A :class:`Trace` is a frozen dataclass of column arrays (n samples), not a numpy structured
array: every consumer reads whole columns (the features want time, insertion and axial force as
1-D float arrays; the plots and the recording want the force and torque as (n, 3) vectors), a
dataclass names each column with its unit and dtype in one place (``deleted_elements`` is an
integer), and its numeric columns stay plain arrays that numpy reductions take as they are.
One sample, as ``Insertion.run`` hands it to its ``on_sample`` hook, is a :class:`Sample`.

The CSV (:data:`CSV_HEADER`, 12 columns) is the trace with the vectors spelled out per
component; :func:`write_csv` and :func:`read_csv` are its one writer and reader.
"""
import os
import secrets
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from corneal_cut_sim.errors import InputError

CSV_HEADER = ("time_s,insertion_m,force_x_n,force_y_n,force_z_n,torque_x_nm,torque_y_nm,"
              "torque_z_nm,axial_force_n,deleted_elements,kinetic_energy_j,internal_energy_j")
#: CSV columns of each trace field (the vectors take three)
_CSV_SPAN = {"time_s": 1, "insertion_m": 1, "force_n": 3, "torque_nm": 3, "axial_force_n": 1,
             "deleted_elements": 1, "kinetic_energy_j": 1, "internal_energy_j": 1}
N_COLUMNS = sum(_CSV_SPAN.values())


class Sample(NamedTuple):
    """One sample of a :class:`Trace` (same fields, one value each; force_n, torque_nm (3,))."""

    time_s: float
    insertion_m: float
    force_n: np.ndarray
    torque_nm: np.ndarray
    axial_force_n: float
    deleted_elements: int
    kinetic_energy_j: float
    internal_energy_j: float

    @property
    def wrench(self):
        """(6,) force N and torque N m."""
        return np.concatenate([self.force_n, self.torque_nm])

    @property
    def energy_ratio(self):
        """Kinetic / internal energy (-), NaN where the internal energy is not positive."""
        return _energy_ratio(np.float64(self.kinetic_energy_j), np.float64(self.internal_energy_j))


def _energy_ratio(ke, ie):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ie > 0, ke / np.where(ie > 0, ie, 1.0), np.nan)[()]


@dataclass(frozen=True, eq=False)
class Trace:
    """n samples of one insertion (arrays, SI units).

    time_s (n,) s from the start of the approach; insertion_m (n,) m of the tip from first
    contact (negative during the approach); force_n (n, 3) N and torque_nm (n, 3) N m: the
    tissue's wrench on the blade, moments about the tip; axial_force_n (n,) N: -F . blade axis
    (positive resisting insertion); deleted_elements (n,) int64 (-1: unknown);
    kinetic_energy_j, internal_energy_j (n,) J (NaN: unknown)."""

    time_s: np.ndarray
    insertion_m: np.ndarray
    force_n: np.ndarray
    torque_nm: np.ndarray
    axial_force_n: np.ndarray
    deleted_elements: np.ndarray
    kinetic_energy_j: np.ndarray
    internal_energy_j: np.ndarray

    def __post_init__(self):
        n = len(np.atleast_1d(self.time_s))
        for f in fields(self):
            dtype = np.int64 if f.name == "deleted_elements" else np.float64
            a = np.asarray(getattr(self, f.name), dtype=dtype)
            shape = (n, 3) if _CSV_SPAN[f.name] == 3 else (n,)
            if a.size == 0:
                a = a.reshape(shape)
            if a.shape != shape:
                raise ValueError(f"trace column {f.name} must have shape {shape}, got {a.shape}")
            object.__setattr__(self, f.name, a)

    @classmethod
    def from_samples(cls, samples):
        """The trace of a sequence of :class:`Sample` (or tuples in its field order)."""
        cols = list(zip(*samples)) or [() for _ in fields(cls)]
        return cls(*cols)

    @classmethod
    def zeros(cls, n):
        """n samples of zeros."""
        return cls.from_columns(np.zeros((n, N_COLUMNS)))

    @classmethod
    def from_columns(cls, a):
        """The trace of an (n, 12) array in CSV_HEADER's column order."""
        a = np.asarray(a, dtype=float)
        if a.ndim != 2 or a.shape[1] != N_COLUMNS:
            raise ValueError(f"trace columns must be (n, {N_COLUMNS}), got {a.shape}")
        out, k = [], 0
        for f in fields(cls):
            span = _CSV_SPAN[f.name]
            out.append(a[:, k] if span == 1 else a[:, k:k + span])
            k += span
        return cls(*out)

    def to_columns(self):
        """(n, 12) float array in CSV_HEADER's column order."""
        return np.column_stack([getattr(self, f.name) for f in fields(self)]).astype(float)

    def __len__(self):
        return len(self.time_s)

    def __getitem__(self, k):
        """An int: that :class:`Sample`; a slice, index array or mask: a Trace of those."""
        if isinstance(k, (int, np.integer)):
            return Sample(*(getattr(self, f.name)[k] for f in fields(self)))
        return Trace(*(getattr(self, f.name)[k] for f in fields(self)))

    def __iter__(self):
        return (self[k] for k in range(len(self)))

    def __eq__(self, other):
        """Same length and the same values in every column (NaN equal to NaN)."""
        if not isinstance(other, Trace):
            return NotImplemented
        return len(other) == len(self) and all(
            np.array_equal(getattr(self, f.name), getattr(other, f.name), equal_nan=True)
            for f in fields(self))

    __hash__ = None

    @property
    def wrench(self):
        """(n, 6) force N and torque N m."""
        return np.column_stack([self.force_n, self.torque_nm])

    def energy_ratio(self):
        """(n,) kinetic / internal energy (-), NaN where the internal energy is not positive."""
        return _energy_ratio(self.kinetic_energy_j, self.internal_energy_j)

    def non_finite_count(self):
        """Number of NaN or Inf values over every column."""
        return int(np.count_nonzero(~np.isfinite(self.to_columns())))

    def until_retract(self):
        """The samples up to the first where the insertion goes back (the insertion and hold of
        a commanded trajectory that ends with a retract); the whole trace if it never does."""
        back = np.flatnonzero(np.diff(self.insertion_m) < -1e-12)
        return self[:back[0] + 1] if back.size else self


def _format_row(r):
    r = r + 0.0  # no negative zeros
    return ",".join([f"{r[0]:.6f}", f"{r[1]:.9e}"] + [f"{v:.9e}" for v in r[2:9]]
                    + [str(int(r[9]))] + [f"{v:.9e}" for v in r[10:]])


def _create_temp(folder, suffix):
    """(fd, path) of a new file in folder, created exclusively with mode 0o666 less the umask
    (as open() makes any other output), for an atomic write by rename."""
    while True:
        path = os.path.join(folder, f".tmp-{secrets.token_hex(6)}{suffix}")
        try:
            return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), path
        except FileExistsError:
            continue


def write_csv(path, trace):
    """Write the trace under CSV_HEADER atomically (a temporary file in the same folder,
    renamed into place), with the permissions of any other output (0o666 less the umask)."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = _create_temp(folder, ".csv")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(CSV_HEADER + "\n")
            for r in trace.to_columns():
                fh.write(_format_row(r) + "\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def read_csv(path):
    """The :class:`Trace` of a CSV written by :func:`write_csv`. Raises InputError naming the
    file if its header is not CSV_HEADER or a row does not hold 12 numbers."""
    path = os.fspath(path)
    with open(path) as fh:
        header = fh.readline().rstrip("\r\n")
        if header != CSV_HEADER:
            raise InputError(f"{path}: not a corneal_cut_sim trace CSV (its header is "
                             f"{header[:60]!r}...)")
        body = fh.read().splitlines()
    try:
        a = (np.loadtxt(body, delimiter=",", ndmin=2) if any(line.strip() for line in body)
             else np.zeros((0, N_COLUMNS)))
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from exc
    if a.shape[1] != N_COLUMNS:
        raise InputError(f"{path}: rows must hold {N_COLUMNS} values, got {a.shape[1]}")
    return Trace.from_columns(a)
