"""``logger=tensorboard|csv|wandb`` through ``torchrl.record.loggers``: tiny real training runs, read back."""

from __future__ import annotations

import csv
import importlib.util

import numpy as np
import pytest
from PIL import Image

from hybridnav.evaluation.curves import read_scalars
from hybridnav.training import run_settings, train
from hybridnav.training.run_logger import CSV_DIR, HPARAMS_RUN, RunLogger

from conftest import TINY_RUN, compose_cfg

# Two batches on a 10x10 map; evaluated at 256 (periodic) and 512 (final), each with an episode image.
TINY = [
    *TINY_RUN,
    "train.total_frames=512",
    "train.eval_every=256",
    "train.eval_episodes=4",
    "train.checkpoint_every=0",
    "algo.minibatch_size=128",
]


def test_tensorboard_run_is_read_by_the_curves_reader(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "run"
    result = train(compose_cfg(*TINY), run)
    assert result.frames == 512
    events = EventAccumulator(str(run))  # the event files sit in the run dir itself, as before
    events.Reload()
    tags = events.Tags()
    assert {"train/fps", "train/success_rate", "eval/success_rate", "loss/objective"} <= set(tags["scalars"])
    assert [e.step for e in events.Scalars("eval/success_rate")] == [256, 512]
    assert "config/text_summary" in tags["tensors"] and "eval/episode" in tags["images"]
    # hybridnav.evaluation.curves reads every event file under the run (hparams/ included): same points
    points = read_scalars(run)
    assert [step for step, _ in points] == [256, 512]
    assert points[-1][1] == pytest.approx(result.last_eval_success)
    # the hyperparameters with the last eval success, in their own run for TensorBoard's HPARAMS tab
    hp = EventAccumulator(str(run / HPARAMS_RUN))
    hp.Reload()
    assert "_hparams_/experiment" in hp.PluginTagToContent("hparams")
    assert hp.Scalars(f"{HPARAMS_RUN}/eval/success_rate")[0].value == pytest.approx(result.last_eval_success)


def test_csv_run_writes_scalars_config_and_images(tmp_path):
    run = tmp_path / "run"
    result = train(compose_cfg(*TINY, "logger=csv"), run)
    out = run / CSV_DIR
    with open(out / "scalars" / "eval" / "success_rate.csv") as fh:
        rows = [(int(step), float(value)) for step, value in csv.reader(fh)]
    assert [step for step, _ in rows] == [256, 512] and rows[-1][1] == pytest.approx(result.last_eval_success)
    with open(out / "scalars" / "train" / "fps.csv") as fh:
        assert [int(step) for step, _ in csv.reader(fh)] == [256, 512]
    assert (out / "scalars" / "loss" / "objective.csv").is_file()
    assert "frames_per_batch: 256" in (out / "texts" / "config0.txt").read_text()
    for step in (256, 512):
        with Image.open(out / "images" / "eval" / f"episode_{step}.png") as png:
            assert png.format == "PNG" and png.size[0] > 50
    assert not list(run.glob("events.out.tfevents.*"))  # no TensorBoard files on the side


def test_csv_run_logger_logs_an_image_without_training(tmp_path):
    run_log = RunLogger(tmp_path, run_settings(compose_cfg("logger=csv")).logger, 100, 0, progress="lines")
    run_log.log_config({"a": {"b": 1}}, ("x",))
    run_log.scalars({"x": 0.5, "y/z": 2.0}, 7)
    image = np.zeros((4, 6, 3), dtype=np.uint8)
    image[1, 2] = (255, 0, 0)
    run_log.image("eval/episode", image, 7)
    run_log.close()
    with Image.open(tmp_path / CSV_DIR / "images" / "eval" / "episode_7.png") as png:
        assert np.array_equal(np.asarray(png), image)
    assert (tmp_path / CSV_DIR / "scalars" / "y" / "z.csv").read_text() == "7,2.0\n"


@pytest.mark.skipif(importlib.util.find_spec("wandb") is not None, reason="needs a machine without wandb")
def test_wandb_without_wandb_is_a_clear_error_before_anything_is_written(tmp_path):
    with pytest.raises(ValueError, match=r"'logger\.name' is 'wandb' but the wandb package is not installed"):
        train(compose_cfg(*TINY, "logger=wandb"), tmp_path / "run")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["logger.flush_secs=0"], r"'logger\.flush_secs' must be >= 1"),
        (["logger=csv", "+logger.flush_secs=30"], r"unknown config key 'logger\.flush_secs'"),
        (["logger.name=mlflow"], r"'logger\.name' must be one of \('tensorboard', 'csv', 'wandb'\)"),
    ],
)
def test_bad_logger_settings_name_the_key(overrides, match):
    with pytest.raises(ValueError, match=match):
        run_settings(compose_cfg(*overrides))
