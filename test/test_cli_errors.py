"""The command line's error boundary and output-path rule: bad input is one line on stderr and
exit 2, before any work; a bug keeps its traceback and exits 1. No FE run here: where a command
would build a model, the model build is replaced by a spy that fails the test if called."""
import pytest

from corneal_cut_sim import cli, outputs
from corneal_cut_sim.bags.errors import BagError, ReplayError
from corneal_cut_sim.calibration import CalibrationError
from corneal_cut_sim.errors import (ConfigError, CornealCutSimError, InputError,
                                    OutputPathError)
from corneal_cut_sim.fe.errors import FEInputError, InstabilityError
from corneal_cut_sim.node_checks import PoseRejected
from corneal_cut_sim.paper import PaperTargetsError
from corneal_cut_sim.recording import RecordingError

SIM = ["simulate", "--velocity-mm-s", "2", "--iop-mmhg", "15"]


@pytest.fixture
def no_model(monkeypatch):
    """Building a model (Insertion or a validate / calibrate run) fails the test."""
    from corneal_cut_sim import calibration, validation
    from corneal_cut_sim.scenario import insertion

    def forbidden(*args, **kwargs):
        raise AssertionError("the model was built before the output paths were checked")
    monkeypatch.setattr(insertion, "Insertion", forbidden)
    monkeypatch.setattr(validation, "run_grid", forbidden)
    monkeypatch.setattr(calibration, "calibrate", forbidden)


def one_error_line(capsys, argv):
    """Run the CLI in-process; assert exit 2 and exactly one line `error: ...` on stderr."""
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_hierarchy():
    for cls in (InputError, ConfigError, OutputPathError, PoseRejected, FEInputError,
                InstabilityError, BagError, ReplayError, RecordingError, PaperTargetsError,
                CalibrationError):
        assert issubclass(cls, CornealCutSimError), cls
    for cls in (ConfigError, OutputPathError, PoseRejected, FEInputError):
        assert issubclass(cls, InputError), cls
    assert issubclass(PaperTargetsError, ConfigError)
    # builtin bases kept: existing `except ValueError` / `except RuntimeError` still catch them
    assert issubclass(FEInputError, ValueError) and issubclass(InstabilityError, RuntimeError)
    assert issubclass(RecordingError, RuntimeError)
    assert PoseRejected("too_fast", "jump of 2 mm").reason == "too_fast"


@pytest.mark.parametrize("args, words", [
    (["--velocity-mm-s", "0", "--iop-mmhg", "15"], "--velocity-mm-s must be positive"),
    (["--velocity-mm-s", "-3", "--iop-mmhg", "15"], "--velocity-mm-s must be positive"),
    (["--velocity-mm-s", "fast", "--iop-mmhg", "15"], "invalid float value: 'fast'"),
    (["--velocity-mm-s", "2", "--iop-mmhg", "90"], "--iop-mmhg must lie in 0-60 mmHg"),
    (["--velocity-mm-s", "2", "--iop-mmhg", "15", "--mesh", "fine"],
     "invalid choice: 'fine' (choose from 'realtime', 'refined', 'paper')"),
])
def test_bad_simulate_input(tmp_path, capsys, no_model, args, words):
    line = one_error_line(capsys, ["simulate", *args, "--out", str(tmp_path / "run.csv")])
    assert words in line
    assert not list(tmp_path.iterdir())


def test_missing_required_option_is_one_line(capsys):
    line = one_error_line(capsys, ["simulate", "--velocity-mm-s", "2", "--iop-mmhg", "15"])
    assert "required: --out" in line and "simulate --help" in line


@pytest.mark.parametrize("text, words", [
    ("- 1\n- 2\n", "must be a mapping of key: value, got a list"),
    ("material: 5\n", "material must be a mapping"),
    ("approach_m: [\n", "cannot read scenario file"),
    ("speed: 3\n", "unknown key(s) ['speed']"),
])
def test_malformed_config_is_one_line_naming_the_file(tmp_path, capsys, no_model, text, words):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    line = one_error_line(capsys, [*SIM, "--config", str(cfg), "--out", str(tmp_path / "r.csv")])
    assert words in line and str(cfg) in line
    assert not (tmp_path / "r.csv").exists()


def test_output_parent_not_creatable_fails_before_the_model(tmp_path, capsys, no_model):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    out = blocker / "runs" / "run.csv"
    line = one_error_line(capsys, [*SIM, "--out", str(out)])
    assert line == (f"error: cannot write --out {out}: cannot create the folder "
                    f"{blocker / 'runs'}: Not a directory")


def test_missing_output_folder_is_created(tmp_path, monkeypatch):
    """`simulate --out nope/run.csv`: the folder is made before the run (stand-in model)."""
    import numpy as np
    from corneal_cut_sim.scenario import insertion
    from corneal_cut_sim.scenario.trace import CSV_HEADER, Trace

    class Tiny:
        def __init__(self, cfg):
            assert (tmp_path / "nope").is_dir()  # made before the model is built

        def sample_counts(self):
            return (2, 0)

        def run(self, progress=None, on_sample=None):
            rows = np.zeros((3, 12))
            rows[:, 8] = [0.0, 0.1, 0.05]
            return Trace.from_columns(rows)
    monkeypatch.setattr(insertion, "Insertion", Tiny)
    out = tmp_path / "nope" / "run.csv"
    assert cli.main([*SIM, "--out", str(out)]) == 0
    assert out.read_text().startswith(CSV_HEADER)
    assert len(out.read_text().splitlines()) == 4


@pytest.mark.parametrize("option", ["--out", "--plot"])
def test_existing_output_refused_before_the_model(tmp_path, capsys, no_model, option):
    old = tmp_path / ("old.png" if option == "--plot" else "old.csv")
    old.write_text("an earlier run")
    argv = [*SIM, "--out", str(tmp_path / "new.csv"), option, str(old)]
    line = one_error_line(capsys, argv)
    assert line == f"error: {option} {old} exists already; remove it or choose another path"
    assert old.read_text() == "an earlier run"
    assert sorted(p.name for p in tmp_path.iterdir()) == [old.name]


def test_validate_refuses_a_folder_with_an_earlier_run(tmp_path, capsys, no_model):
    out = tmp_path / "val"
    out.mkdir()
    (out / "validation.md").write_text("earlier")
    line = one_error_line(capsys, ["validate", "--out", str(out), "--velocities-mm-s", "2",
                                   "--iops-mmhg", "15"])
    assert f"--out {out} holds an earlier run ({out / 'validation.md'} exists" in line
    assert (out / "validation.md").read_text() == "earlier"


@pytest.mark.parametrize("args, words", [
    (["--iops-mmhg", "15,abc"], "argument --iops-mmhg: must be comma-separated numbers"),
    (["--velocities-mm-s", "0"], "bad grid point 0 mm/s"),
])
def test_bad_validate_input(tmp_path, capsys, no_model, args, words):
    line = one_error_line(capsys, ["validate", "--out", str(tmp_path / "v"), *args])
    assert words in line
    assert not (tmp_path / "v").exists()


def test_calibrate_refuses_an_existing_out(tmp_path, capsys, no_model):
    old = tmp_path / "cal.yaml"
    old.write_text("failure_stress_pa: 1.0e6\n")
    line = one_error_line(capsys, ["calibrate", "--out", str(old)])
    assert "exists already" in line and old.read_text() == "failure_stress_pa: 1.0e6\n"


def test_make_bags_bad_input_and_uncreatable_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert "--rate-hz must be positive" in one_error_line(
        capsys, ["make-bags", "--out", str(tmp_path / "b"), "--rate-hz", "0"])
    assert "--velocities-mm-s must be positive" in one_error_line(
        capsys, ["make-bags", "--out", str(tmp_path / "b"), "--velocities-mm-s", "1,-2"])
    assert "cannot create the folder" in one_error_line(
        capsys, ["make-bags", "--out", str(blocker / "bags")])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_replay_refuses_existing_csv_before_reading_the_bag(tmp_path, capsys):
    csv = tmp_path / "old.csv"
    csv.write_text("kept")
    line = one_error_line(capsys, ["replay", str(tmp_path / "no_bag"), "--out",
                                   str(tmp_path / "out"), "--csv", str(csv)])
    assert line == f"error: --csv {csv} exists already; remove it or choose another path"
    assert csv.read_text() == "kept" and not (tmp_path / "out").exists()


def test_multi_line_messages_become_one_line(capsys, monkeypatch):
    def fails(args):
        raise ReplayError("the node exited with code 3\n(what was recorded is in out)")
    monkeypatch.setattr(cli, "cmd_demo", fails)
    assert one_error_line(capsys, ["demo"]) == \
        "error: the node exited with code 3; (what was recorded is in out)"


def test_unexpected_exception_keeps_its_traceback_and_exits_1(capsys, monkeypatch):
    def bug(args):
        raise RuntimeError("a bug in a command")
    monkeypatch.setattr(cli, "cmd_demo", bug)
    assert cli.main(["demo"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("Traceback (most recent call last):")
    assert "in bug" in err and err.rstrip().endswith("RuntimeError: a bug in a command")
    assert "error: " not in err


COMMANDS = ("demo", "bench", "simulate", "make-bags", "replay", "validate", "calibrate", "node")


def help_text(capsys, command):
    with pytest.raises(SystemExit) as info:
        cli.main([command, "--help"])
    assert info.value.code == 0
    return capsys.readouterr().out


def test_help_lists_every_mesh_preset_and_the_defaults(capsys):
    from corneal_cut_sim.scenario.eye_mesh import PRESETS
    texts = {c: help_text(capsys, c) for c in COMMANDS}
    for name, text in texts.items():
        usage, description = text.split("\n\n")[:2]  # usage, then the description paragraph
        assert usage.startswith(f"usage: corneal-cut-sim {name}"), name
        assert len(description) > 60, name
        assert not description.startswith(("options:", "positional")), name
    assert set(PRESETS) >= {"realtime", "refined", "paper"}
    for name in ("simulate", "validate", "calibrate", "bench"):
        flat = " ".join(texts[name].split())
        assert "--mesh {" + ",".join(PRESETS) + "}" in flat and "(default: realtime)" in flat, name
    validate = " ".join(texts["validate"].split())
    assert "--rerun FOLDER|FILE.rrd" in validate and "FOLDER/<run>.rrd" in validate
    assert "(default: 15,16,17,18)" in validate
    assert "(default: 1000.0)" in texts["make-bags"] and "(default: 120.0)" in texts["replay"]
    assert "(default: None)" not in "".join(texts.values())


def test_outputs_helper(tmp_path):
    f = outputs.claim_file(tmp_path / "a" / "b" / "run.csv", "--out")
    assert f.parent.is_dir() and not f.exists()
    assert list(f.parent.iterdir()) == []  # the write probe is gone
    f.write_text("x")
    with pytest.raises(OutputPathError, match="exists already"):
        outputs.claim_file(f, "--out")
    assert outputs.claim_file(f, replace=True) == f and f.read_text() == "x"
    with pytest.raises(OutputPathError, match="exists already"):
        outputs.claim_file(f.parent, replace=True)  # a folder is never replaced
    folder = tmp_path / "bags"
    (folder / "insertion_2mm_s").mkdir(parents=True)
    assert outputs.claim_folder(folder, "--out", patterns=["insertion_1mm_s"]) == folder
    with pytest.raises(OutputPathError, match="insertion_2mm_s exists already"):
        outputs.claim_folder(folder, "--out", patterns=["insertion_1mm_s", "insertion_2mm_s"])
    with pytest.raises(OutputPathError, match="holds an earlier run"):
        outputs.claim_folder(folder, "--out")  # default: new or empty
    with pytest.raises(OutputPathError, match=f"cannot write {f / 'x.csv'}: No space"):
        with outputs.writing(f / "x.csv"):
            raise OSError(28, "No space left on device")


def test_calibrate_writes_a_new_out_and_its_log(tmp_path, capsys, monkeypatch):
    """calibrate --out into a missing folder (stand-in fit: no FE run): the YAML is written and
    the fit's log reaches stdout."""
    import yaml
    from corneal_cut_sim import calibration

    def fit(cfg, max_evaluations, log, recordings, executor):
        log("A = 1.0000 MPa: residuals [0.0] N")
        return {"failure_stress_pa": 1.5e6, "cutting_toughness_j_m2": 250.0, "rms_peak_error_n": 0.01,
                "rms_error_n": 0.02, "conditions": [(2e-3, 2000.0, 0.1)],
                "iop_reference_pa": 2000.0, "iop_exponent_toughness": 1.5,
                "iop_exponent_strength": 0.5, "peak_evaluations": [1], "evaluations": [1, 2]}
    monkeypatch.setattr(calibration, "calibrate", fit)
    out = tmp_path / "fits" / "cal.yaml"
    assert cli.main(["calibrate", "--out", str(out)]) == 0
    assert yaml.safe_load(out.read_text()) == {
        "failure_stress_pa": 1.5e6, "cutting_toughness_j_m2": 250.0, "iop_reference_pa": 2000.0,
        "iop_exponent_toughness": 1.5, "iop_exponent_strength": 0.5}
    text = capsys.readouterr().out
    assert "A = 1.0000 MPa: residuals" in text and f"wrote {out}" in text
