"""The console: one line per log event, third-party noise filtered, a step-counting training bar."""

from __future__ import annotations

import io
import logging
import types
import warnings

from aermani import console


def test_lightning_lines_reach_the_root_handlers_once_without_the_tip(capsys):
    stream = io.StringIO()
    handler = logging.StreamHandler(stream)
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        console.setup()
        lg = logging.getLogger("lightning.pytorch.utilities.rank_zero")
        lg.info("GPU available: False, used: False")
        lg.info("💡 Tip: For seamless cloud logging, try installing [litlogger](https://pypi.org/project/litlogger/)")
    finally:
        root.removeHandler(handler)
    assert stream.getvalue().splitlines() == ["GPU available: False, used: False"]
    assert "GPU available" not in capsys.readouterr().err  # Lightning's own stderr handler is gone


def test_known_harmless_warnings_are_dropped_and_others_kept():
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        console.setup()
        warnings.warn("Found 25 module(s) in eval mode at the start of training. This may lead to ...", UserWarning)
        warnings.warn("`isinstance(treespec, LeafSpec)` is deprecated", DeprecationWarning)
        warnings.warn("something this project should hear about", UserWarning)
    assert [str(w.message) for w in seen] == ["something this project should hear about"]


def test_summary_block_aligns_its_rows(capsys):
    text = console.summary("train mlp", {"run folder": "/runs/a", "val/rmse_norm": "0.5000"})
    lines = capsys.readouterr().out.splitlines()
    assert lines == text.splitlines() and lines[0].startswith("== train mlp ")
    assert lines[1].index("/runs/a") == lines[2].index("0.5000")


def test_training_bar_counts_the_run_steps_when_training_by_steps():
    from aermani.training.progress_bar import StepProgressBar

    bar = StepProgressBar()
    bar._trainer = types.SimpleNamespace(max_steps=3000, max_epochs=-1, num_training_batches=12)
    assert bar.total_train_batches == 3000 and bar._get_train_description(0).strip() == "Steps"
    bar._trainer.max_steps = -1  # closed-form fits run one epoch: the epoch bar
    assert bar.total_train_batches == 12 and bar._get_train_description(0).startswith("Epoch 0")


def test_progress_counts_and_stays_silent_off_a_terminal(capsys):
    done = []
    with console.progress(3, "flights", "sim s") as advance:
        for _ in range(3):
            advance()
            done.append(1)
    out = capsys.readouterr()
    assert len(done) == 3 and out.out == "" and out.err == ""
