"""`corneal-cut-sim simulate`: the CSV contract, determinism, and bad input at the edge."""
import re

import numpy as np
import pytest

from corneal_cut_sim.cli import main
from corneal_cut_sim.scenario.trace import CSV_HEADER, read_csv

TINY = "half: true\ntravel_m: 0.4e-3\nhold_s: 0.02\n"


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    cfg = d / "tiny.yaml"
    cfg.write_text(TINY)
    outs = []
    for k in range(2):
        out = d / f"run{k}.csv"
        plot = ["--plot", str(d / "run0.png")] if k == 0 else []
        assert main(["simulate", "--velocity-mm-s", "2", "--iop-mmhg", "15", "--config", str(cfg),
                     "--out", str(out), *plot]) == 0
        outs.append(out)
    return outs


def test_plot_written_and_not_trivial(tiny_runs):
    import matplotlib.image as mpimg
    png = tiny_runs[0].with_suffix(".png")
    assert png.stat().st_size > 20_000
    img = mpimg.imread(png)
    assert img.shape[0] > 300 and img.shape[1] > 800
    assert len(np.unique(img[..., :3].reshape(-1, 3), axis=0)) > 10  # more than one colour


def test_unwritable_plot_keeps_the_csv(tmp_path, capsys, monkeypatch):
    """Writing the plot fails after the run (a full disk, stood in for): one error line, exit 2,
    the CSV written before it is kept."""
    from corneal_cut_sim import figures

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(figures, "plot_run", full_disk)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY.replace("0.4e-3", "0.1e-3"))
    out = tmp_path / "run.csv"
    code = main(["simulate", "--velocity-mm-s", "2", "--iop-mmhg", "15", "--config", str(cfg),
                 "--out", str(out), "--plot", str(tmp_path / "plots" / "run.png")])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and err == [f"error: cannot write {tmp_path / 'plots' / 'run.png'}: "
                                 "No space left on device"]
    assert out.read_text().startswith(CSV_HEADER)


def test_csv_contract(tiny_runs):
    text = tiny_runs[0].read_text().splitlines()
    assert text[0] == CSV_HEADER
    tr = read_csv(tiny_runs[0])
    assert tr.non_finite_count() == 0
    np.testing.assert_allclose(np.diff(tr.time_s), 1 / 200, atol=1e-9)  # 200 Hz
    assert tr.insertion_m[0] < 0 < tr.insertion_m[-1]  # insertion negative before contact
    assert np.all(tr.axial_force_n[tr.insertion_m < -0.05e-3] == 0)  # no force well before contact
    assert tr.axial_force_n.max() > 0.01  # the tissue resists insertion


def test_csv_mode_is_that_of_other_outputs(tiny_runs):
    """The CSV gets 0o666 less the umask, as the PNG beside it (not mkstemp's 0600)."""
    import os
    umask = os.umask(0)
    os.umask(umask)
    assert tiny_runs[0].stat().st_mode & 0o777 == 0o666 & ~umask
    assert tiny_runs[0].with_suffix(".png").stat().st_mode & 0o777 == 0o666 & ~umask


def test_deterministic_byte_identical(tiny_runs):
    assert tiny_runs[0].read_bytes() == tiny_runs[1].read_bytes()


@pytest.mark.parametrize("args,match", [
    (["--velocity-mm-s", "0", "--iop-mmhg", "15"], "velocity"),
    (["--velocity-mm-s", "2", "--iop-mmhg", "75"], "0-60 mmHg"),
    (["--velocity-mm-s", "2", "--iop-mmhg", "15", "--mesh", "huge"], "invalid choice: 'huge'"),
])
def test_bad_cli_input(tmp_path, capsys, args, match):
    out = tmp_path / "x.csv"
    assert main(["simulate", *args, "--out", str(out)]) == 2
    assert match in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.iterdir())


@pytest.mark.parametrize("text,match", [("speed: 3\n", "unknown key"),
                                        ("approach_m: '2 mm'\n", "must be a number"),
                                        ("approach_m: -1.0e-3\n", "already inside|outside the tissue"),
                                        ("material:\n  b: -2\n", "b must be positive")])
def test_bad_config(tmp_path, capsys, text, match):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(text)
    out = tmp_path / "x.csv"
    assert main(["simulate", "--velocity-mm-s", "2", "--iop-mmhg", "15", "--config", str(cfg),
                 "--out", str(out)]) == 2
    assert re.search(match, capsys.readouterr().err)
    assert not out.exists()
