"""The named trace record and its CSV: round trip, the unchanged header, atomic writes with the
permissions of any other output, named samples and slices. No FE."""
import os

import numpy as np
import pytest

from corneal_cut_sim.errors import InputError
from corneal_cut_sim.scenario.trace import CSV_HEADER, Sample, Trace, read_csv, write_csv

#: the header as simulate has always written it, spelled out
HEADER_TEXT = ("time_s,insertion_m,force_x_n,force_y_n,force_z_n,torque_x_nm,torque_y_nm,"
               "torque_z_nm,axial_force_n,deleted_elements,kinetic_energy_j,internal_energy_j")


def _trace(n=40, seed=1):
    """A trace whose values the CSV's formats hold exactly (6 decimals for time, 10 significant
    digits elsewhere), with a negative zero and a NaN energy."""
    rng = np.random.default_rng(seed)

    def sig10(a):
        return np.array([float(f"{v:.9e}") for v in np.ravel(a)]).reshape(np.shape(a))
    t = np.array([float(f"{k * 0.005:.6f}") for k in range(n)])
    force = sig10(rng.normal(scale=0.1, size=(n, 3)))
    force[0, 1] = -0.0
    ke = sig10(rng.uniform(0, 1e-9, n))
    ke[3] = np.nan
    return Trace(t, sig10(np.linspace(-2e-4, 1e-3, n)), force,
                 sig10(rng.normal(scale=1e-4, size=(n, 3))), sig10(-force[:, 2]),
                 np.arange(n) // 7, ke, sig10(rng.uniform(1e-6, 2e-6, n)))


def _mode(path):
    return os.stat(path).st_mode & 0o777


def test_csv_round_trip_and_header(tmp_path):
    tr = _trace()
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    write_csv(a, tr)
    lines = a.read_text().splitlines()
    assert CSV_HEADER == HEADER_TEXT and lines[0] == HEADER_TEXT
    assert len(lines) == len(tr) + 1 and len(lines[1].split(",")) == 12
    assert "-0.0" not in lines[1]  # no negative zeros
    back = read_csv(a)
    assert back == tr  # every column, NaN included
    assert back.deleted_elements.dtype == np.int64
    write_csv(b, back)
    assert a.read_bytes() == b.read_bytes()
    assert read_csv(a) != tr[:-1]


def test_csv_of_an_empty_trace(tmp_path):
    p = tmp_path / "empty.csv"
    write_csv(p, Trace.from_samples([]))
    assert p.read_text() == HEADER_TEXT + "\n"
    assert len(read_csv(p)) == 0


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_csv_mode_follows_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        p = tmp_path / "run.csv"
        write_csv(p, _trace(5))
        with open(tmp_path / "other.txt", "w") as fh:  # any other output
            fh.write("x")
    finally:
        os.umask(old)
    assert _mode(p) == 0o666 & ~umask == _mode(tmp_path / "other.txt")
    assert sorted(x.name for x in tmp_path.iterdir()) == ["other.txt", "run.csv"]  # no temp left


def test_csv_write_is_atomic(tmp_path):
    p = tmp_path / "run.csv"
    write_csv(p, _trace(5))
    before = p.read_bytes()

    class Broken:
        def to_columns(self):
            return np.vstack([_trace(3).to_columns(), np.full((1, 5), 1.0)])  # ragged: fails
    with pytest.raises(Exception):
        write_csv(p, Broken())
    assert p.read_bytes() == before
    assert [x.name for x in tmp_path.iterdir()] == ["run.csv"]
    write_csv(p, _trace(7))  # an existing file is replaced whole
    assert len(read_csv(p)) == 7


def test_read_csv_names_the_file(tmp_path):
    p = tmp_path / "other.csv"
    p.write_text("a,b\n1,2\n")
    with pytest.raises(InputError, match="other.csv: not a corneal_cut_sim trace CSV"):
        read_csv(p)
    p.write_text(HEADER_TEXT + "\n1,2,3\n")
    with pytest.raises(InputError, match="other.csv"):
        read_csv(p)


def test_samples_slices_and_derived_columns():
    tr = _trace(12)
    s = tr[4]
    assert isinstance(s, Sample) and s.time_s == tr.time_s[4] == 0.02
    np.testing.assert_array_equal(s.wrench, np.concatenate([tr.force_n[4], tr.torque_nm[4]]))
    assert s.energy_ratio == pytest.approx(tr.kinetic_energy_j[4] / tr.internal_energy_j[4])
    assert np.isnan(tr[3].energy_ratio)  # NaN kinetic energy
    assert Trace.from_samples(list(tr)) == tr
    part = tr[tr.time_s >= 0.03]
    assert len(part) == 6 and part.time_s[0] == 0.03 and part.force_n.shape == (6, 3)
    assert tr.wrench.shape == (12, 6) and tr.to_columns().shape == (12, 12)
    assert tr.non_finite_count() == 1
    z = Trace.zeros(3)
    z.internal_energy_j[1] = 2.0
    z.kinetic_energy_j[1] = 1.0
    np.testing.assert_array_equal(z.energy_ratio(), [np.nan, 0.5, np.nan])
    with pytest.raises(ValueError, match="force_n must have shape"):
        Trace(np.zeros(3), np.zeros(3), np.zeros((3, 2)), np.zeros((3, 3)), np.zeros(3),
              np.zeros(3), np.zeros(3), np.zeros(3))


def test_until_retract():
    tr = Trace.zeros(6)
    tr.insertion_m[:] = [0.0, 1e-4, 2e-4, 2e-4, 1e-4, 0.0]
    assert len(tr.until_retract()) == 4
    assert len(tr[:4].until_retract()) == 4  # no retract: the whole trace
