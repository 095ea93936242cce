"""experiments/benchmark_cost.py: the per-stage breakdown of a benchmark's log, both log formats, its refusals."""

from __future__ import annotations

import pytest

from experiments import benchmark_cost

OLD = """lr search mlp_lr0.01: 30 s
train mlp_s0 to 500 steps: 40 s
train mlp_s0 to 1000 steps: 40 s
open_loop mlp_s0: 10 s
closed_loop none: 100 s
closed_loop mlp_s0: 120 s
some other line: 5 s
"""
NEW = """generate data: 30 s
train lr_mlp_lr0.01 (lr search): 15 s
train mlp_s0 to 1000 steps: 20 s
train mlp_s0 to 1000 steps: done, skipped
open_loop mlp_s0: 10 s
closed_loop none: 50 s
closed_loop mlp_s0: 60 s
"""


def test_the_stages_of_either_log_format(tmp_path):
    (tmp_path / "old.log").write_text(OLD)
    (tmp_path / "new.log").write_text(NEW)
    assert benchmark_cost.stages(tmp_path / "old.log") == {
        "search": 30, "train mlp": 80, "Table I (open loop)": 10, "Table II (closed loop)": 220}
    assert benchmark_cost.stages(tmp_path / "new.log") == {
        "data": 30, "search": 15, "train mlp": 20, "Table I (open loop)": 10, "Table II (closed loop)": 110}


def test_the_page_gives_each_stage_and_the_totals_with_their_ratio_to_the_baseline(tmp_path, capsys):
    (tmp_path / "old.log").write_text(OLD)
    (tmp_path / "new.log").write_text(NEW)
    assert benchmark_cost.main([f"before={tmp_path / 'old.log'}", f"after={tmp_path / 'new.log'}",
                                "--wall", "before=400", "after=200"]) == 0
    rows = capsys.readouterr().out.splitlines()
    assert rows[0] == "| stage | before [s] | after [s] | before / after |"
    assert [r.split(" | ")[0] for r in rows[2:]] == ["| data", "| search", "| train mlp", "| Table I (open loop)",
                                                     "| Table II (closed loop)", "| steps", "| wall"]
    assert "| train mlp | 80 | 20 | 4.00x |" in rows and "| steps | 340 | 185 | 1.84x |" in rows
    assert "| wall | 400 | 200 | 2.00x |" in rows


@pytest.mark.parametrize("argv, line", [
    (["before"], "log 'before' is not LABEL=VALUE"),
    (["before=/nonexistent.log"], "log before=/nonexistent.log is not a file"),
])
def test_a_bad_argument_is_refused_in_one_line(argv, line, capsys):
    with pytest.raises(SystemExit) as e:
        benchmark_cost.main(argv)
    assert str(e.value) == f"benchmark_cost: {line}"


def test_a_wall_time_of_an_unknown_run_is_refused(tmp_path):
    (tmp_path / "a.log").write_text(NEW)
    with pytest.raises(SystemExit, match=r"--wall names \['b'\], not one of the logs' labels \['a'\]"):
        benchmark_cost.main([f"a={tmp_path / 'a.log'}", "--wall", "b=10"])
