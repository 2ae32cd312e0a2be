"""`corneal-cut-sim bench --json` prints one object with the documented fields (no timing asserted)."""
import json

from corneal_cut_sim.cli import main


def test_bench_json_structure(capsys):
    assert main(["bench", "--json", "--sizes", "2000", "--threads", "1", "--min-time", "0.01"]) == 0
    report = json.loads(capsys.readouterr().out)
    (row,) = report["results"]
    assert {"elements", "threads", "element_steps_per_s"} <= set(row)
    assert 1800 <= row["elements"] <= 2200 and row["threads"] == 1
    assert row["element_steps_per_s"] > 0 and row["bare_kernel_element_steps_per_s"] > 0
    assert 0 < row["ratio_to_bare"]


def test_bench_rejects_unknown_size(capsys):
    assert main(["bench", "--sizes", "1234"]) == 2
    assert "--sizes must be among" in capsys.readouterr().err
