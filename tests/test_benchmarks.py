import json

from benchmarks import throughput, time_to_solve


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
    assert out.with_suffix(".png").is_file()


def test_time_to_solve_tiny(tmp_path):
    out = tmp_path / "s.json"
    code = time_to_solve.main(
        [
            "--task",
            "half_cheetah_jump",
            "--settings",
            "4x1",
            "--heights",
            "0.0",
            "0.05",
            "--duration",
            "0.05",
            "--backend",
            "native",
            "--baseline",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    rows = json.loads(out.read_text())["rows"]
    assert {r["run"] for r in rows} == {"curriculum", "baseline"}
    assert all("wall_time_s" in r and "solved" in r for r in rows)


def test_solver_options_tiny(tmp_path):
    from benchmarks import solver_options

    out = tmp_path / "o.json"
    assert (
        solver_options.main(
            [
                "--task",
                "half_cheetah_jump",
                "--population",
                "4",
                "--duration",
                "0.02",
                "--settings",
                "4x8",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    row = json.loads(out.read_text())["rows"][0]
    assert row["iterations"] == 4 and row["steps_per_s"] > 0 and row["max_qpos_error"] < 1e-3
