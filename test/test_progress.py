"""Progress output: shown on a terminal, silent otherwise (CI logs); simulate's model build has
its own stage before the sample bar (a stand-in model: no FE run)."""
import io
import sys


from corneal_cut_sim import cli, progress


class Terminal(io.StringIO):
    def isatty(self):
        return True


def on_a_terminal(monkeypatch):
    """stderr a terminal (set in the test body: pytest's capture resets it after fixtures)."""
    tty = Terminal()
    monkeypatch.setattr(sys, "stderr", tty)
    return tty


def test_silent_off_a_terminal(capsys):
    assert not sys.stderr.isatty()
    with progress.stage("building the pressurised eye"):
        pass
    b = progress.bar(3, "insertion")
    b.update(3)
    b.close()
    assert capsys.readouterr().err == ""


def test_stage_and_bar_on_a_terminal(monkeypatch):
    terminal = on_a_terminal(monkeypatch)
    with progress.stage("building the pressurised eye"):
        pass
    b = progress.bar(4, "insertion", unit="sample")
    b.update(4)
    b.close()
    text = terminal.getvalue()
    assert "building the pressurised eye [00:00]" in text  # left on screen with its duration
    assert "insertion:   0%" in text and "0/4" in text  # redrawn at most every 0.1 s


def test_simulate_shows_the_model_build_then_the_samples(tmp_path, monkeypatch):
    from corneal_cut_sim.scenario import insertion
    from corneal_cut_sim.scenario.trace import Trace

    class Tiny:
        def __init__(self, cfg):
            pass

        def sample_counts(self):
            return (2, 0)

        def run(self, progress=None, on_sample=None):
            for _ in range(3):
                progress()
            return Trace.zeros(3)
    monkeypatch.setattr(insertion, "Insertion", Tiny)
    terminal = on_a_terminal(monkeypatch)
    assert cli.main(["simulate", "--velocity-mm-s", "2", "--iop-mmhg", "15", "--out",
                     str(tmp_path / "run.csv")]) == 0
    text = terminal.getvalue()
    build = text.index("building the pressurised eye, realtime mesh")
    assert text.index("insertion:   0%", build) > build and "0/3" in text
