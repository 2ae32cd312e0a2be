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
    host = report["host"]  # what the figures depend on besides the code
    assert host["cpu"] and host["cpus"] >= 1 and host["threading_layer"] in ("omp", "tbb",
                                                                            "workqueue")
    assert host["omp_wait_policy"]  # the package's default (PASSIVE), or the user's


def test_bench_rejects_unknown_size(capsys):
    assert main(["bench", "--sizes", "1234"]) == 2
    assert "--sizes must be among" in capsys.readouterr().err


def test_scenario_rtf_table_format():
    """bench --scenario prints one row per model (the timing itself is measured, not tested)."""
    from corneal_cut_sim.bench import format_scenario
    rows = [{"mesh": "realtime", "half": True, "threads": 2, "elements": 660, "travel_m": 6e-4,
             "sim_s": 0.4, "wall_s": 20.0, "rtf": 0.02, "steps": 1000, "mean_dt_s": 4e-4}]
    text = format_scenario(rows)
    assert "realtime" in text and "half" in text and "0.0200" in text


def test_bench_haptic_json_structure(capsys, tmp_path):
    """bench --haptic on a 50 ms insertion: every pose answered in process and over DDS, the
    figures present (the virtual clock's at each FE speed), the histogram written (the speed
    itself is measured, not tested)."""
    png = tmp_path / "h.png"
    assert main(["bench", "--haptic", "--json", "--haptic-s", "0.05", "--png", str(png)]) == 0
    r = json.loads(capsys.readouterr().out)["haptic"]
    i, f, d = r["in_process"], r["fidelity"], r["dds"]
    assert i["answered"] == i["poses"] == 51 and i["latency_p99_ms"] > 0
    assert i["fe_updates"] >= 1 and len(i["cpu_percent_per_core"]) >= 1
    assert f["rms_n"] >= 0 and f["exact_real_time_factor"] > 0
    assert d["poses"] == 51 and d["answered"] + d["unanswered"] == 51 and d["answered"] > 0
    v = r["fidelity_virtual_clock"]
    assert [row["speed"] for row in v] == [1.2, 1.0, 0.8, 0.6]
    assert all(row["rms_n"] >= 0 and row["fe_updates"] >= 1 for row in v)
    assert v[0]["step_us"] < v[-1]["step_us"]          # slower FE: longer steps
    assert png.stat().st_size > 1000


def test_bench_sweep_json_structure(capsys):
    """bench --sweep on tiny insertions: every executor gives the serial bits, the speed-up and
    the overhead per task are measured (positive; never asserted against a goal)."""
    assert main(["bench", "--sweep", "--json", "--sweep-travel-mm", "0.1"]) == 0
    r = json.loads(capsys.readouterr().out)["sweep"]
    assert r["runs"] == 4 and r["same_results"] is True
    assert r["speedup_1_to_2"] > 0 and r["overhead_s"]["local processes"] > 0
    assert set(r["workers"]) == {"1", "2"} and r["workers"]["2"]["threads"] >= 1
