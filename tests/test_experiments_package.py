"""experiments/ as a package: no path edits, runnable from any directory, one reader of a run's metrics.json."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest

from conftest import ROOT
from experiments.runs import UnreadableMetrics, method_of, read_metrics


def test_no_script_or_test_edits_the_import_path():
    edits = re.compile(r"sys\.path\.(insert|append)|sys\.path\s*[+=]|site\.addsitedir")
    offenders = [str(p.relative_to(ROOT)) for folder in ("experiments", "tests", "src") for p in
                 (ROOT / folder).rglob("*.py")
                 if edits.search(p.read_text()) and p.name != "test_experiments_package.py"]
    assert offenders == []


def test_a_script_runs_as_a_module_from_another_directory(tmp_path):
    """With the repository root importable (PYTHONPATH), the working directory is only where relative paths start."""
    (tmp_path / "search" / "mlp_lr0.001").mkdir(parents=True)
    (tmp_path / "search" / "mlp_lr0.001" / "metrics.json").write_text(json.dumps({"val/rmse_norm": 0.3}))
    path = os.pathsep.join([str(ROOT), str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])
    env = {**os.environ, "PYTHONPATH": path}
    proc = subprocess.run([sys.executable, "-m", "experiments.lr_choice", "search", "--table", "lr.md"], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "mlp 0.001\n" and "| mlp | 0.001 | 0.3000 | yes |" in (tmp_path / "lr.md").read_text()


def test_a_runs_metrics_are_read_from_its_folder_or_file_and_an_unreadable_one_is_one_line(tmp_path):
    assert read_metrics(tmp_path / "not_run_yet") == {}
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "metrics.json").write_text(json.dumps({"train/steps": 5}))
    assert read_metrics(tmp_path / "run") == read_metrics(tmp_path / "run" / "metrics.json") == {"train/steps": 5}
    (tmp_path / "run" / "metrics.json").write_text('{"train/steps": 5')  # cut short by hand
    with pytest.raises(UnreadableMetrics) as bad:
        read_metrics(tmp_path / "run")
    assert str(tmp_path / "run" / "metrics.json") in str(bad.value) and "\n" not in str(bad.value)
    (tmp_path / "run" / "metrics.json").write_text("[1, 2]")
    with pytest.raises(UnreadableMetrics, match="holds a list, not a JSON object"):
        read_metrics(tmp_path / "run")


def test_a_tables_command_stops_on_an_unreadable_metrics_json_in_one_line(tmp_path):
    (tmp_path / "mlp_s0").mkdir()
    (tmp_path / "mlp_s0" / "metrics.json").write_text("{")
    proc = subprocess.run([sys.executable, "-m", "experiments.tables", "--open", str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and proc.stderr.strip().splitlines() == [
        f"{tmp_path / 'mlp_s0' / 'metrics.json'} is not valid JSON (Expecting property name enclosed in double "
        "quotes: line 1 column 2 (char 1)); rerun the step that writes it"]


@pytest.mark.parametrize("name, method", [("mlp_s2", "mlp"), ("linear_window_s10", "linear_window"), ("none", "none"),
                                          ("asmc_integral", "asmc_integral"), ("gp_sx", "gp_sx")])
def test_seed_folders_belong_to_their_method(name, method):
    assert method_of(name) == method
