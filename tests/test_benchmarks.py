import json
from pathlib import Path

import numpy as np
import pytest

import mjx_curriculum as mc
from benchmarks import throughput, time_to_solve

RESULTS = Path(__file__).resolve().parent.parent / "benchmarks" / "results"


def test_throughput_tiny(tmp_path):
    out = tmp_path / "t.json"
    code = throughput.main(
        [
            "--tasks",
            "half_cheetah_jump",
            "--populations",
            "4",
            "--backends",
            "native",
            "--duration",
            "0.05",
            "--repeats",
            "1",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    data = json.loads(out.read_text())
    row = data["rows"][0]
    for key in [
        "task",
        "backend",
        "population",
        "steps_per_s",
        "seconds_per_generation",
        "compile_s",
        "device_kind",
    ]:
        assert key in row
    assert row["steps_per_s"] > 0 and data["machine"]["cpu_count"] >= 1
    assert data["complete"] is True and "cpu_model" in data["machine"]
    assert out.with_suffix(".png").is_file() and not out.with_name("t.json.tmp").exists()


def test_throughput_native_iterations_and_a_population_around_a_jump(tmp_path, capsys):
    out = tmp_path / "n.json"
    vault = RESULTS / "laikago_h100host_native_256_retime_maxcontact0.1_0.40m_knots.npz"
    args = ["--tasks", "laikago_jump", "--populations", "2", "--backends", "native", "--duration", "0.02"]
    args += ["--repeats", "1", "--out", str(out)]
    around = f"{vault}:curriculum_stage0_best_knots"
    assert throughput.main([*args, "--native-iterations", "4", "20", "--around", around]) == 0
    data = json.loads(out.read_text())
    assert [r["native_iterations"] for r in data["rows"]] == [4, 20]
    assert data["options"]["around"] == around and data["options"]["native_iterations"] == [4, 20]
    assert throughput.main(args) == 0  # one row at the default cap
    assert [r["native_iterations"] for r in json.loads(out.read_text())["rows"]] == [mc.NATIVE_ITERATIONS]
    capsys.readouterr()
    for bad in (["--native-iterations", "0"], ["--around", f"{vault}:missing"], ["--around", "nofile.npz:k"]):
        assert throughput.main([*args, *bad]) == 2, bad
        assert capsys.readouterr().err.startswith("error: ")


def test_throughput_keeps_rows_of_a_stopped_run(tmp_path, monkeypatch):
    # A time limit that stops the run at its second row leaves the first row on disk.
    out = tmp_path / "t.json"
    calls = []
    real = throughput.measure

    def measure(*args, **kwargs):
        calls.append(args)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(throughput, "measure", measure)
    args = ["--tasks", "half_cheetah_jump", "--populations", "2", "3", "--backends", "native"]
    with pytest.raises(KeyboardInterrupt):
        throughput.main([*args, "--duration", "0.02", "--repeats", "1", "--out", str(out)])
    data = json.loads(out.read_text())
    assert data["complete"] is False
    assert [r["population"] for r in data["rows"]] == [2]


def test_throughput_tiny_warp(tmp_path, capsys):
    from mjx_curriculum import _warp

    args = ["--tasks", "half_cheetah_jump", "--populations", "2", "--backends", "mjx-warp"]
    args += ["--duration", "0.02", "--repeats", "1", "--out", str(tmp_path / "w.json")]
    if not _warp.available():
        assert throughput.main(args) == 2 and "warp-lang" in capsys.readouterr().err
        return
    assert throughput.main([*args, "--warp-chunks", "0"]) == 2
    assert "--warp-chunks must be >= 1" in capsys.readouterr().err
    # 0.02 s of the cheetah is 4 control steps: a chunk of 3 becomes 2, the largest divisor up to 3.
    assert throughput.main([*args, "--warp-chunks", "1", "3"]) == 0
    rows = json.loads((tmp_path / "w.json").read_text())["rows"]
    assert [r["warp_chunk"] for r in rows] == [1, 2]
    for row in rows:
        assert row["backend"] == "mjx-warp" and row["mjx_impl"] == "warp" and row["steps_per_s"] > 0


def test_solver_convergence_tiny(tmp_path, capsys):
    from benchmarks import solver_convergence

    out = tmp_path / "c.json"
    spec = (
        str(RESULTS / "laikago_cpu_native_256_0.325-0.40m_from_0.30m_knots.npz")
        + ":curriculum_stage0_best_knots"
    )
    args = ["--knots", f"{spec}@0.325", f"{spec}@0.0", "--duration", "0.1", "--out", str(out)]
    assert solver_convergence.main([*args, "--iterations", "20", "4"]) == 0
    data = json.loads(out.read_text())
    assert [(r["iterations"], r["height"]) for r in data["rows"]] == [
        (4, 0.325),
        (4, 0.0),
        (20, 0.325),
        (20, 0.0),
    ]
    assert data["options"]["iterations"] == [4, 20] and isinstance(data["unconverged"], list)
    for bad, message in (
        (["--knots", spec], "FILE.npz:KEY@HEIGHT"),
        (["--knots", f"{spec}x@0.1"], "holds no"),
        (["--knots", f"{spec}@0.9"], "outside"),
        ([*args, "--iterations", "0"], ">= 1"),
        ([*args, "--preset", "nope"], "--preset"),
    ):
        assert solver_convergence.main([*bad, "--out", str(out)]) == 2, bad
        assert message in capsys.readouterr().err, bad


def test_time_to_solve_tiny(tmp_path):
    out, plot = tmp_path / "s.json", tmp_path / "s.png"
    flags = "--heights 0.0 0.05 --duration 0.05 --no-check"
    args = [
        "--task",
        "half_cheetah_jump",
        "--settings",
        "4x1",
        "3x1",
        "--seeds",
        "0",
        "1",
        "--backend",
        "native",
    ]
    code = time_to_solve.main([*args, "--flags", flags, "--baseline", "--out", str(out), "--plot", str(plot)])
    assert code == 0
    doc = json.loads(out.read_text())
    rows = doc["rows"]
    assert {r["run"] for r in rows} == {"curriculum", "baseline"} and len(rows) == 8
    assert all("wall_time_s" in r and "solved" in r for r in rows)
    # Every other option is the experiment's fast preset, as the experiment resolves it.
    config = rows[0]["config"]
    assert config["sigma"] == 0.1 == config["sigma_max"] and config["stop_when_solved"]
    assert config["fitness_options"]["settle_weight"] == 20.0 and config["heights"] == [0.0, 0.05]
    table = {(t["run"], t["population"]): t for t in doc["success"]}
    assert set(table) == {(r, p) for r in ("curriculum", "baseline") for p in (3, 4)}
    for (run, pop), t in table.items():
        these = [r for r in rows if r["run"] == run and r["population"] == pop]
        assert t["seeds"] == 2 and t["success_rate"] == sum(r["solved"] for r in these) / 2
    assert plot.stat().st_size > 0
    # Rows already written are not run again.
    assert time_to_solve.main([*args, "--flags", flags, "--baseline", "--out", str(out)]) == 0
    assert len(json.loads(out.read_text())["rows"]) == 8
    # A row added later keeps the keys that the file's writer did not make, such as a note.
    out.write_text(json.dumps({**json.loads(out.read_text()), "note": "how these rows ran"}))
    more = [*args[:2], "--settings", "3x1", "--seeds", "2", *args[-2:]]
    assert time_to_solve.main([*more, "--flags", flags, "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert len(doc["rows"]) == 9 and doc["note"] == "how these rows ran"


def test_time_to_solve_sends_mujoco_warnings_to_a_file(tmp_path, monkeypatch, capfd, mujoco_warning):
    import mjx_curriculum as mc

    real = mc.run_curriculum

    def warns(*a, **k):  # a diverging simulation inside the run, as a diverging member's
        mujoco_warning()
        return real(*a, **k)

    monkeypatch.setattr(mc, "run_curriculum", warns)
    out = tmp_path / "s.json"
    args = ["--task", "half_cheetah_jump", "--settings", "3x1", "--backend", "native"]
    args += ["--flags", "--heights 0.0 --duration 0.05 --no-check", "--out", str(out)]
    assert time_to_solve.main(args) == 0
    seen = capfd.readouterr()
    log = tmp_path / "s.mujoco.log"
    assert "Nan, Inf or huge value" in log.read_text()
    assert "WARNING" not in seen.out + seen.err
    assert f"MuJoCo logged 1 warnings to {log}" in seen.err


def test_time_to_solve_stops_on_request_and_resumes(tmp_path, monkeypatch, capsys):
    import mjx_curriculum as mc
    from mjx_curriculum import search as search_lib

    out = tmp_path / "s.json"
    args = ["--task", "half_cheetah_jump", "--settings", "3x2", "--backend", "native", "--baseline"]
    args += ["--flags", "--heights 0.0 --duration 0.05 --no-check", "--out", str(out)]
    real = mc.run_baseline

    def asked_to_stop(*a, **k):
        mc.request_stop()  # as the first Ctrl-C does
        return real(*a, **k)

    monkeypatch.setattr(mc, "run_baseline", asked_to_stop)
    assert time_to_solve.main(args) == 130
    assert "interrupted" in capsys.readouterr().err
    assert [r["run"] for r in json.loads(out.read_text())["rows"]] == ["curriculum"]
    assert not search_lib.host.interrupted
    monkeypatch.setattr(mc, "run_baseline", real)
    assert time_to_solve.main(args) == 0
    assert [r["run"] for r in json.loads(out.read_text())["rows"]] == ["curriculum", "baseline"]


def test_time_to_solve_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    out = tmp_path / "s.json"
    assert time_to_solve.main(["--task", "nope", "--out", str(out)]) == 2
    assert (
        time_to_solve.main(["--task", "half_cheetah_jump", "--flags", "--sigma -1", "--out", str(out)]) == 2
    )
    err = capsys.readouterr().err
    assert "unknown task" in err and "sigma" in err and "Traceback" not in err
    assert not out.exists()


def test_success_table_counts_per_run_and_population_and_takes_the_true_median():
    def row(run, pop, seed, solved, wall):
        return {"run": run, "population": pop, "seed": seed, "solved": solved, "wall_time_s": wall}

    rows = [
        row("curriculum", 64, 0, True, 300.0),
        row("curriculum", 64, 1, True, 100.0),
        row("curriculum", 64, 2, False, 50.0),
        row("curriculum", 16, 0, True, 30.0),
        row("curriculum", 16, 1, True, 10.0),
        row("curriculum", 16, 2, True, 20.0),
        row("baseline", 64, 0, False, 900.0),
    ]
    table = {(t["run"], t["population"]): t for t in time_to_solve.success_table(rows)}
    assert set(table) == {("curriculum", 16), ("curriculum", 64), ("baseline", 64)}
    # Two solved: the mean of the middle two, not the upper one; unsolved runs don't count.
    assert table["curriculum", 64]["median_solved_wall_s"] == 200.0
    assert table["curriculum", 64]["solved"] == 2 and table["curriculum", 64]["seeds"] == 3
    assert table["curriculum", 16]["median_solved_wall_s"] == 20.0
    assert table["curriculum", 16]["success_rate"] == 1.0
    assert table["baseline", 64]["median_solved_wall_s"] is None
    assert table["baseline", 64]["success_rate"] == 0.0


def test_recorded_success_tables_match_their_rows():
    results = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
    files = sorted(results.glob("time_to_solve_*.json"))
    assert files
    for f in files:
        doc = json.loads(f.read_text())
        if "success" in doc:  # a hand-noted partial record has rows and a note instead
            assert doc["success"] == time_to_solve.success_table(doc["rows"]), f.name


def test_plot_success_merges_files_and_refuses_a_run_twice(tmp_path, capsys):
    from benchmarks import plot_success

    def row(run, pop, seed, solved, task="half_cheetah_jump"):
        return {
            "run": run,
            "task": task,
            "population": pop,
            "generations": 150,
            "seed": seed,
            "solved": solved,
            "wall_time_s": 10.0 + seed,
        }

    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"rows": [row("curriculum", 16, 0, False), row("curriculum", 16, 1, True)]}))
    b.write_text(json.dumps({"rows": [row("curriculum", 64, 0, True), row("baseline", 64, 0, False)]}))
    png = tmp_path / "s.png"
    assert plot_success.main([str(a), str(b), "--out", str(png)]) == 0
    assert png.stat().st_size > 0
    table = time_to_solve.success_table(plot_success.merge_rows([a, b]))
    assert {(t["run"], t["population"], t["solved"], t["seeds"]) for t in table} == {
        ("curriculum", 16, 1, 2),
        ("curriculum", 64, 1, 1),
        ("baseline", 64, 0, 1),
    }
    capsys.readouterr()
    # The same run in two files, or rows of two tasks: one line, exit 2, no plot.
    dup = tmp_path / "dup.json"
    dup.write_text(json.dumps({"rows": [row("curriculum", 16, 1, False)]}))
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"rows": [row("curriculum", 32, 0, True, task="laikago_jump")]}))
    for files in ([a, dup], [a, other], [tmp_path / "missing.json"]):
        png2 = tmp_path / "no.png"
        assert plot_success.main([*map(str, files), "--out", str(png2)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1
        assert not png2.exists()


def test_tuning_tiny(tmp_path):
    from benchmarks import tuning

    out = tmp_path / "o.json"
    args = ["--task", "half_cheetah_jump", "--population", "4", "--duration", "0.02"]
    args += ["--accuracy-duration", "0.05", "--repeats", "1", "--variants", "base", "it2_ls4"]
    assert tuning.main([*args, "--out", str(out)]) == 0
    rows = {r["variant"]: r for r in json.loads(out.read_text())["rows"]}
    assert set(rows) == {"base", "it2_ls4"}
    assert all(r["steps_per_s"] > 0 for r in rows.values())
    # The unmodified scene in float32 MJX against converged float64 C: close on 10 calm steps.
    assert rows["base"]["max_qpos_error"] < 1e-3
    assert tuning.main(["--variants", "nonsense", "--out", str(out)]) == 2
    # A second run (another XLA flag set, say) adds its rows instead of replacing the file's.
    again = [*args[: args.index("--variants")], "--variants", "base", "--tag", "again"]
    assert tuning.main([*again, "--out", str(out)]) == 0
    tags = [(r["variant"], r["tag"]) for r in json.loads(out.read_text())["rows"]]
    assert tags == [("base", ""), ("it2_ls4", ""), ("base", "again")]


def test_tuning_warp_variants(tmp_path):
    from benchmarks import tuning
    from mjx_curriculum import _warp

    if not _warp.available():
        pytest.skip("warp-lang is not installed")
    out = tmp_path / "w.json"
    args = ["--task", "half_cheetah_jump", "--population", "4", "--duration", "0.02", "--mjx-impl", "warp"]
    args += ["--accuracy-duration", "0.05", "--repeats", "1", "--variants", "base", "tol1e-5"]
    assert tuning.main([*args, "--out", str(out)]) == 0
    rows = {r["variant"]: r for r in json.loads(out.read_text())["rows"]}
    assert {r["mjx_impl"] for r in rows.values()} == {"warp"}
    assert rows["tol1e-5"]["edits"] == {"tolerance": 1e-5}
    # Warp's float32 physics against converged float64 C on 10 calm steps.
    assert rows["base"]["max_qpos_error"] < 1e-3
    with pytest.raises(SystemExit) as bad:  # argparse's own exit on an unknown choice
        tuning.main(["--mjx-impl", "pallas", "--out", str(out)])
    assert bad.value.code == 2


def test_replay_tiny(tmp_path):
    from benchmarks import replay

    knots = tmp_path / "k.npz"
    np.savez(knots, k=np.full((20, 6), 0.1, np.float32))
    out = tmp_path / "r.json"
    args = ["--task", "half_cheetah_jump", "--knots", f"{knots}:k", "--height", "0.1", "--duration", "0.1"]
    args += ["--backends", "mjx", "native", "--repeats", "2", "--batch", "3", "--out", str(out)]
    assert replay.main(args) == 0
    result = json.loads(out.read_text())
    for backend in ("mjx", "native"):
        for context in ("alone", "member_0_of_3"):
            entry = result["backends"][backend][context]
            assert len(entry["rows"]) == 2
            # A CPU is deterministic, and a calm 0.1 s motion does not depend on its batch.
            assert entry["distinct_outcomes"] == 1
    alone = result["backends"]["native"]["alone"]["rows"][0]["final_position"]
    np.testing.assert_allclose(result["float64_mj_step"]["final_position"], alone, atol=1e-3)
    # The native evaluation's own controls, stepped through mj_step, repeat it exactly.
    assert result["scored_controls_mj_step"]["max_abs_qpos_difference"] == 0.0
    assert result["native_iterations"] == mc.NATIVE_ITERATIONS
    assert replay.main([*args[:-2], "--batch", "1", "--out", str(out)]) == 2
    assert replay.main([*args[:-2], "--native-iterations", "0", "--out", str(out)]) == 2
    assert replay.main(["--knots", f"{knots}:missing", "--height", "0", "--out", str(out)]) == 2
    np.savez(knots, k=np.zeros(20, np.float32))
    assert replay.main(["--knots", f"{knots}:k", "--height", "0", "--out", str(out)]) == 2


def test_height_tolerance_tiny(tmp_path, capsys):
    from benchmarks import height_tolerance

    results = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
    vault = f"{results}/laikago_h100host_native_256_retime_maxcontact0.1_0.40m_knots.npz:curriculum_stage0_best_knots"
    out = tmp_path / "h.json"
    # At the scene's 4 solver iterations, the physics the vault was found on (converged, it fails).
    args = ["--jump", f"{vault}@0.40", "--span", "0.005", "--step", "0.005", "--native-iterations", "4"]
    args += ["--out", str(out)]
    assert height_tolerance.main(args) == 0
    result = json.loads(out.read_text())
    assert result["preset"] == "fast" and result["max_body_contact_s"] == 0.1
    assert result["fitness_options"]["native_iterations"] == 4
    assert result["machine"]["cpu_count"] >= 1
    (row,) = result["rows"]
    assert row["offsets_m"] == [-0.005, 0.0, 0.005]
    assert row["success"] == [False, True, False]  # the vault succeeds on its own box only
    assert row["band_m"] == [0.0, 0.0]
    assert "  .      S      .  band [0.0, 0.0]" in capsys.readouterr().out
    assert result["knot_noise"] is None and "knot_noise" not in row
    # --knot-noise: the jump's own knots succeed, none of 4 draws at 0.1 rad does.
    assert height_tolerance.main([*args, "--knot-noise", "0", "0.1", "--draws", "4"]) == 0
    result = json.loads(out.read_text())
    assert result["knot_noise"] == {"sigmas": [0.0, 0.1], "draws": 4, "seed": 0}
    assert result["rows"][0]["knot_noise"]["successes"] == [4, 0]
    assert "successes of 4: 0: 4, 0.1: 0" in capsys.readouterr().out
    knots = tmp_path / "k.npz"
    np.savez(knots, k=np.zeros((20, 5), np.float32))
    for bad in (
        ["--jump", f"{vault}"],  # no height
        ["--jump", f"{vault}@high"],
        ["--jump", f"{knots}:missing@0.1"],
        ["--jump", f"{knots}:k@0.1"],  # 5 action dimensions, not 6
        ["--jump", f"{vault}@-0.1"],
        ["--jump", f"{vault}@0.4", "--step", "0"],
        ["--jump", f"{vault}@0.4", "--span", "-1"],
        ["--jump", f"{vault}@0.4", "--preset", "nope"],
        ["--jump", f"{vault}@0.4", "--knot-noise", "-0.1"],
        ["--jump", f"{vault}@0.4", "--knot-noise", "0.1", "--draws", "0"],
        ["--task", "half_cheetah_jump"],  # no default jumps for the cheetah
    ):
        assert height_tolerance.main([*bad, "--out", str(out)]) == 2, bad
        assert capsys.readouterr().err.startswith("error: ")


def test_jump_height_searches_the_trunks_peak_per_force_limit(tmp_path, capsys):
    from benchmarks import jump_height

    out = tmp_path / "j.json"
    args = ["--population", "8", "--generations", "3", "--duration", "0.3", "--force-scales", "1", "0.05"]
    assert jump_height.main([*args, "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["options"]["native_iterations"] == mc.NATIVE_ITERATIONS
    strong, weak = result["rows"]
    assert (strong["force_scale"], weak["force_scale"]) == (1.0, 0.05)
    for row in (strong, weak):
        curve = row["best_per_generation_m"]
        assert len(curve) == 3 and curve == sorted(curve)  # the best so far never falls
        assert np.asarray(row["best_knots"]).shape == (20, 6)
        if row["upright"]:  # its score was its height: the replay of the best repeats it
            assert row["best_peak_m"] == pytest.approx(curve[-1], abs=1e-5)
        assert row["rise_m"] == pytest.approx(row["best_peak_m"] - result["standing_m"])
    # Servos at full strength lift the trunk above where it stands; at 5 % they cannot hold it up.
    assert strong["upright"] and strong["rise_m"] > 0.0
    assert weak["best_peak_m"] < strong["best_peak_m"]
    assert "force scale" in capsys.readouterr().out
    for bad in (["--population", "1"], ["--force-scales", "0"], ["--min-upright", "2"], ["--sigma", "0"]):
        assert jump_height.main([*bad, "--generations", "1"]) == 2, bad
        assert capsys.readouterr().err.startswith("error: ")
    with pytest.raises(SystemExit) as exc:  # argparse refuses an unknown task, with its exit code 2
        jump_height.main(["--task", "nope"])
    assert exc.value.code == 2


def test_height_tolerance_of_a_run_record(tmp_path, capsys):
    from benchmarks import height_tolerance

    results = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
    seed5 = results / "laikago_cpu_native_fast_preset_from_flat_seed5"
    out = tmp_path / "b.json"
    # Seed 5's last solved stage (10, 0.2375 m) is the only one this high; the 0.25 m stage after it failed.
    # At the scene's 4 solver iterations, the physics these runs were made on.
    args = [
        "--run",
        str(seed5),
        "--min-height",
        "0.23",
        "--span",
        "0",
        "--step",
        "0.01",
        "--native-iterations",
        "4",
    ]
    args += ["--out", str(out)]
    assert height_tolerance.main(args) == 0
    (row,) = json.loads(out.read_text())["rows"]
    assert row["stage"] == 10 and row["height_m"] == 0.2375 and row["run"] == str(seed5)
    assert row["jump"].endswith("_knots.npz:curriculum_stage10_best_knots@0.2375")
    assert row["next"] == {"box_m": 0.25, "success": False, "generations": 300}
    assert row["success"] == [True] and row["band_m"] == [0.0, 0.0]
    assert "next: 0.25 m failed in 300" in capsys.readouterr().out

    # A run folder (metrics.json and best_knots.npz as the experiments write them); its last stage has no next.
    vault = results / "laikago_h100host_native_256_retime_maxcontact0.1_0.40m_knots.npz"
    folder = tmp_path / "run"
    folder.mkdir()
    with np.load(vault) as z:
        np.savez(folder / "best_knots.npz", curriculum_stage1_best_knots=z["curriculum_stage0_best_knots"])
    stage = {"env": {"box_height": 0.40}, "success": True, "generations": 7}
    failed = {"env": {"box_height": 0.35}, "success": False, "generations": 300}
    (folder / "metrics.json").write_text(json.dumps({"curriculum": {"stages": [failed, stage]}}))
    assert (
        height_tolerance.main(
            ["--run", str(folder), "--span", "0", "--native-iterations", "4", "--out", str(out)]
        )
        == 0
    )
    (row,) = json.loads(out.read_text())["rows"]
    assert row["stage"] == 1 and row["next"] is None and row["success"] == [True]
    assert "next: none" in capsys.readouterr().out

    (tmp_path / "broken_metrics.json").write_text("{")
    np.savez(tmp_path / "broken_knots.npz", k=np.zeros(3))
    (tmp_path / "empty_metrics.json").write_text(json.dumps({"note": "no stages"}))
    np.savez(tmp_path / "empty_knots.npz", k=np.zeros(3))
    for bad in (
        ["--run", str(tmp_path / "missing")],
        ["--run", str(tmp_path / "broken")],
        ["--run", str(tmp_path / "empty")],
        ["--run", str(seed5), "--min-height", "0.3"],  # no solved stage that high
        ["--run", str(seed5), "--min-height", "-1"],
        ["--run", str(seed5), "--native-iterations", "0"],
    ):
        assert height_tolerance.main([*bad, "--out", str(out)]) == 2, bad
        assert capsys.readouterr().err.startswith("error: ")


def test_tuning_scene_edits(tmp_path):
    import mjx_curriculum as mc
    from benchmarks import tuning

    base = mc.tasks.get("laikago_jump")
    task = tuning.variant_task(base, {"failure_condim": 1, "iterations": 2}, tmp_path)
    m, m0 = task.mj_model, base.mj_model
    assert m.opt.iterations == 2 and m0.opt.iterations == 4
    for name in ("FR_shank", "trunk_collision"):
        assert m.geom(name).condim == 1 and m0.geom(name).condim == 3
    assert m.geom("FR_foot").condim == 3
    # Everything else the same model (MjSpec.to_xml keeps 6 significant digits).
    np.testing.assert_allclose(m.body_mass, m0.body_mass, rtol=1e-6)
    np.testing.assert_allclose(m.jnt_range, m0.jnt_range, atol=1e-5)
    np.testing.assert_allclose(task.home_qpos, base.home_qpos)
    assert (m.opt.integrator, m.opt.cone, m.opt.jacobian, m.opt.enableflags, m.opt.disableflags) == (
        m0.opt.integrator,
        m0.opt.cone,
        m0.opt.jacobian,
        m0.opt.enableflags,
        m0.opt.disableflags,
    )


def test_executable_bytes_is_per_call_not_the_process_peak():
    import jax
    import jax.numpy as jnp

    def f(x):
        return jnp.cumsum(x * 2.0)

    small = throughput.executable_bytes(jax.jit(f).lower(jnp.zeros(1000)).compile())
    large = throughput.executable_bytes(jax.jit(f).lower(jnp.zeros(100_000)).compile())
    # Measured after the large one, the small call still reports its own size.
    again = throughput.executable_bytes(jax.jit(f).lower(jnp.zeros(1000)).compile())
    assert small is not None and large > 50 * small and again == small >= 8000


def test_refine_study_tiny(tmp_path):
    from benchmarks import refine_study

    knots = tmp_path / "k.npz"
    np.savez(knots, k=np.full((5, 6), 0.1, np.float32))
    out = tmp_path / "r.json"
    args = ["--task", "half_cheetah_jump", "--knots", f"{knots}:k", "--height", "0.0", "--duration", "0.04"]
    args += ["--windows", "2", "--steps", "2", "--out", str(out)]
    assert refine_study.main(args) == 0
    row = json.loads(out.read_text())["rows"][0]
    assert row["window"] == "2" and len(row["grad_norms"]) == 2 and row["finite"]
    assert row["utility_after"] >= row["utility_before"]
    assert refine_study.main(["--knots", f"{knots}:missing", "--height", "0", "--out", str(out)]) == 2
    assert refine_study.main([*args[:-2], "--windows", "0", "--out", str(out)]) == 2


def test_end_pose_names_what_touches_the_box_at_the_end(tmp_path, capsys, monkeypatch):
    # The H100 run's 0.05 m jump ends off the box; its 0.10 m jump ends with a hind foot still on
    # the box (docs/RESULTS.md), a success all the same: the test times only the trunk's contact.
    from benchmarks import end_pose

    results = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
    h100 = results / "laikago_h100_mjx_fast_preset_from_flat_seed1"
    out = tmp_path / "e.json"
    # At the scene's 4 solver iterations, the C replay these ends were recorded with (docs/RESULTS.md).
    at4 = ["--native-iterations", "4"]
    assert end_pose.main(["--run", str(h100), "--run", str(h100), *at4, "--out", str(out)]) == 0
    result = json.loads(out.read_text())  # the second record's bests, the same knots, not again
    assert result["fitness_options"]["native_iterations"] == 4
    rows = result["rows"]
    assert [(r["stage"], r["height_m"]) for r in rows] == [(1, 0.05), (2, 0.1)]  # flat ground skipped
    assert all(r["success_here"] for r in rows)
    assert rows[0]["touching_box"] == [] and rows[1]["touching_box"] == ["RL_foot"]
    assert rows[1]["torso_end_m"][0] > 0.9 + 0.4  # the trunk is well past the box's far edge (0.90 m)
    assert (result["succeed_here"], result["succeed_touching_box"]) == (2, 1)
    assert rows[0]["end_box_gap_m"] > 0.01 and rows[1]["end_box_gap_m"] <= 0  # the fitness's view agrees
    assert (result["succeed_end_off_box"], result["gap_contacts_disagree"]) == (1, 0)
    printed = capsys.readouterr().out
    assert "end: off the box" in printed and "end: RL_foot" in printed

    # The last state's contacts, directly: the home pose on flat ground touches no box; over a
    # 0.10 m box and raised 9 cm, the same pose's feet press 1 cm into the box's top.
    task = mc.tasks.get("laikago_jump")
    home = task.mj_model.key("home").qpos
    assert mc.check.touching_box(task, mc.EnvParams(box_height=0.0), home) == []
    qpos = home.copy()
    qpos[0], qpos[2] = 0.65, qpos[2] + 0.09  # over the box's middle (0.40 to 0.90 m)
    assert mc.check.touching_box(task, mc.EnvParams(box_height=0.10), qpos) == list(
        sorted(mc.constants.LAIKAGO_FEET)
    )

    # Without --run, the records in benchmarks/results: one in an older layout is passed over.
    records = tmp_path / "records"
    records.mkdir()
    for suffix in ("_metrics.json", "_knots.npz"):
        (records / f"laikago_a{suffix}").write_bytes(Path(f"{h100}{suffix}").read_bytes())
    solved = {"env": {"box_height": 0.1}, "success": True, "generations": 3}
    (records / "laikago_b_metrics.json").write_text(json.dumps({"stages": [solved]}))
    np.savez(records / "laikago_b_knots.npz", stage0=np.zeros((20, 6)))  # not curriculum_stage0_...
    monkeypatch.setattr(end_pose, "_R", str(records))
    assert end_pose.main(["--out", str(out)]) == 0
    assert [r["run"] for r in json.loads(out.read_text())["rows"]] == [str(records / "laikago_a")] * 2
    assert "skipped " + str(records / "laikago_b") in capsys.readouterr().err

    for bad in (
        ["--run", str(tmp_path / "missing")],
        ["--run", str(h100), "--min-height", "0.2"],  # no solved stage that high
        ["--run", str(h100), "--min-height", "-1"],
        ["--run", str(h100), "--preset", "nope"],
        ["--run", str(h100), "--native-iterations", "0"],
    ):
        assert end_pose.main([*bad, "--out", str(out)]) == 2, bad
        assert capsys.readouterr().err.startswith("error: ")


@pytest.mark.parametrize(
    ("name", "card", "quoted"),
    [
        # (warp_chunk or backend, population) -> env-steps/s as benchmarks/results/README.md quotes it.
        # The box in Warp's collisions (the fix of benchmarks/NOTES.md item 63): the record of now.
        (
            "throughput_laikago_warp_chunks_h100_box_fixed",
            "H100",
            {(1, 4096): 2.93e6, (50, 4096): 5.15e6, ("native", 4096): 3.82e5},
        ),
        # Before that fix, kept as the history the docs quote.
        (
            "throughput_laikago_warp_chunks_h100",
            "H100",
            {(1, 4096): 2.95e6, (50, 4096): 5.21e6, ("native", 4096): 7.09e5},
        ),
        (
            "throughput_laikago_warp_chunks_h200",
            "H200",
            {
                (1, 4096): 3.09e6,
                (50, 4096): 5.31e6,
                (50, 16384): 1.10e7,
                (100, 4096): 5.35e6,
                ("native", 4096): 7.70e5,
            },
        ),
    ],
)
def test_recorded_warp_chunk_throughput_is_as_quoted(name, card, quoted):
    # The records behind the README's throughput numbers: one run each, every row on the named card
    # (native rows on its host), and the quoted numbers are theirs to three figures.
    data = json.loads((RESULTS / f"{name}.json").read_text())
    assert card in data["machine"]["device_kind"]
    rows = {(r["warp_chunk"] or r["backend"], r["population"]): r for r in data["rows"]}
    for key, value in quoted.items():
        assert float(f"{rows[key]['steps_per_s']:.3g}") == value, key
    for r in data["rows"]:
        assert r["num_steps"] == 2000 and r["task"] == "laikago_jump"
        assert (card in r["device_kind"]) == (r["backend"] == "mjx-warp")
    # Fewer calls into Warp never ran slower in these records.
    for pop in {p for _, p in rows}:
        chunked = [rows[(k, pop)]["steps_per_s"] for k in (1, 50, 100) if (k, pop) in rows]
        assert chunked == sorted(chunked)


def test_neighbourhood_classes_where_a_jumps_perturbations_end(tmp_path, capsys):
    from benchmarks import neighbourhood

    results = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
    knots = results / "laikago_h100_warp_4096_from_seed3_0.325m_knots.npz"
    out = tmp_path / "n.json"
    # At sigma 0 every draw is the jump: the Warp run's 0.35 m best, which C MuJoCo at 20 lands.
    jump = f"{knots}:curriculum_stage1_best_knots@0.35"
    args = ["--jump", jump, "--box", "0.35", "--sigma", "0", "--draws", "3", "--batch", "2"]
    assert neighbourhood.main([*args, "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["jump"]["class"] == "success" and result["options"]["action_map"] == "mirrored"
    rows = result["classes"]
    assert rows["success"]["count"] == 3 and sum(r["count"] for r in rows.values()) == 3
    assert rows["success"]["best_utility"] == pytest.approx(result["jump"]["utility"], abs=1e-6)
    assert rows["success"]["median_utility"] == pytest.approx(result["jump"]["utility"], abs=1e-6)
    # Carried to the independent map it is the same motion, so the same score, up to the float32
    # rounding of the 12-D interpolation (its sums run in another order) grown over a 4 s jump.
    assert neighbourhood.main([*args, "--action-map", "independent", "--out", str(out)]) == 0
    independent = json.loads(out.read_text())
    assert independent["options"]["action_map"] == "independent"
    assert independent["jump"]["utility"] == pytest.approx(result["jump"]["utility"], abs=1e-3)
    # The 0.375 m stage's retimed start stands in front of the box, and so do the draws around it at
    # sigma 0.1 (all 512 of the recorded study's).
    start = f"{knots}:curriculum_stage2_initial_knots@0.35"
    args = ["--jump", start, "--box", "0.375", "--sigma", "0.1", "--draws", "3", "--out", str(out)]
    assert neighbourhood.main(args) == 0
    result = json.loads(out.read_text())
    assert result["jump"]["class"] == "before" and result["jump"]["utility"] < -60
    assert result["classes"]["before"]["count"] == 3
    assert result["classes"]["before"]["best_utility"] < -60
    assert "beyond_fallen" in capsys.readouterr().out
    for bad in (["--sigma", "-1"], ["--draws", "0"], ["--box", "1"], ["--native-iterations", "0"]):
        assert neighbourhood.main(["--jump", jump, "--box", "0.35", *bad]) == 2, bad
        assert capsys.readouterr().err.startswith("error: ")
    assert neighbourhood.main(["--jump", f"{knots}:nokey@0.35", "--box", "0.35"]) == 2
    assert "has no array 'nokey'" in capsys.readouterr().err
