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
        warnings.warn("Found 25 module(s) in eval mode at the start of training. This may lead to ...", UserWarning,
                      stacklevel=1)
        warnings.warn("`isinstance(treespec, LeafSpec)` is deprecated", DeprecationWarning, stacklevel=1)
        warnings.warn("something this project should hear about", UserWarning, stacklevel=1)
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


def test_progress_off_a_terminal_logs_plain_lines_at_its_interval(caplog):
    now = [0.0]
    lines = []
    plain = console.PlainProgress(100, "training", "steps", done=20, interval_s=30, clock=lambda: now[0],
                                  emit=lines.append)
    now[0] = 10.0
    assert plain.update(30) is None and lines == []  # within the interval: quiet
    now[0] = 40.0
    plain.update(60, "val/rmse_norm 0.5")
    # 40 steps in 40 s (a resumed run's rate counts only the steps this process made), 40 left
    assert lines == ["training 60/100 steps (60%) | 1 steps/s | elapsed 0:00:40 | eta 0:00:40 | val/rmse_norm 0.5"]
    now[0] = 41.0
    assert plain.update(61) is None and len(lines) == 1
    with caplog.at_level(logging.INFO, logger="aermani.progress"):
        with console.progress(3, "flights", "sim s") as advance:
            for _ in range(3):
                advance()
    assert [r.getMessage().split(" | ")[0] for r in caplog.records] == ["flights 3/3 sim s (100%)"]


def test_progress_interval_refuses_what_is_not_seconds(monkeypatch):
    import pytest

    from aermani.errors import UserError

    monkeypatch.setenv("AERMANI_PROGRESS_S", "soon")
    with pytest.raises(UserError, match="AERMANI_PROGRESS_S='soon'"):
        console.plain_interval_s()


def test_terminal_bar_keeps_one_clock_over_the_epochs_of_a_run():
    import time

    import lightning as L
    import rich
    import torch
    from torch.utils.data import DataLoader, TensorDataset

    from aermani.training.progress_bar import StepProgressBar

    class Slow(L.LightningModule):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Linear(2, 1)

        def training_step(self, batch, _):
            time.sleep(0.02)
            return self.w(batch[0]).pow(2).mean()

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.01)

    bar = StepProgressBar(console_kwargs={"force_terminal": True, "file": io.StringIO(), "width": 100})
    trainer = L.Trainer(max_steps=30, max_epochs=-1, logger=False, enable_checkpointing=False, callbacks=[bar],
                        enable_model_summary=False, accelerator="cpu")
    loader = DataLoader(TensorDataset(torch.ones(20, 2)), batch_size=4)  # 5 steps an epoch: 6 epochs
    try:
        start = time.perf_counter()
        trainer.fit(Slow(), loader)
        wall = time.perf_counter() - start
    finally:
        rich.reconfigure()  # Lightning pointed rich's global console at the StringIO
    task = bar.progress.tasks[bar.train_progress_bar_id]
    assert task.completed == task.total == 30 and trainer.current_epoch >= 5
    # the whole run's time (30 steps of >= 20 ms), not the last epoch's 5 steps (a task reset per epoch)
    assert 30 * 0.02 <= task.finished_time <= wall
    assert 0 < task.speed <= 1 / 0.02  # the rate the bar shows, steps per second: each step sleeps 20 ms
