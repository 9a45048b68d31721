"""What a run reports: scalars, the config and eval episode images through a ``torchrl.record.loggers``
logger (``logger=tensorboard`` (default), ``csv`` or ``wandb``), and console feedback (bar or log lines).

The backends write:

* ``tensorboard`` (:class:`~torchrl.record.loggers.TensorboardLogger`): event files straight into the run
  directory (scalars, the config as text ``config``, images), and at the end the flattened config with the
  last value of each metric in ``<run>/hparams`` (TensorBoard's HPARAMS tab);
* ``csv`` (:class:`~torchrl.record.loggers.CSVLogger`): ``<run>/csv/scalars/<tag>.csv`` ("step,value" lines),
  ``<run>/csv/texts/config0.txt`` and ``<run>/csv/images/<tag>_<step>.png``;
* ``wandb`` (:class:`~torchrl.record.loggers.WandbLogger`): a W&B run named after the run directory, with
  its files in ``<run>/wandb``; the config as the run's config, images as ``wandb.Image``.

Scalar tags are the same for every backend (``train/*``, ``eval/*``, ``loss/*``, ``time/*``).
"""

from __future__ import annotations

import logging
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf
from torchrl.record.loggers import CSVLogger, Logger, TensorboardLogger
from tqdm import tqdm

from hybridnav.config import CSVSettings, LoggerSettings, TensorboardSettings, WandbSettings

log = logging.getLogger("hybridnav.train")

#: Subdirectory of the run directory for ``logger=csv`` (``<run>/csv/scalars/...``).
CSV_DIR = "csv"
#: Subdirectory of the run directory for TensorBoard's hyperparameter summary (``<run>/hparams``).
HPARAMS_RUN = "hparams"


def flatten(node: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dict -> ``{"a.b": value}`` with TensorBoard-friendly values (lists and None as str)."""
    out: dict[str, Any] = {}
    if isinstance(node, dict):
        for k, v in node.items():
            out.update(flatten(v, f"{prefix}{k}."))
        return out
    key = prefix[:-1]
    out[key] = node if isinstance(node, (bool, int, float, str)) else str(node)
    return out


def make_logger(settings: LoggerSettings, run_dir: str | Path) -> Logger:
    """The ``torchrl.record.loggers`` logger that ``settings`` (the ``logger`` group) names, writing under
    ``run_dir``."""
    run_dir = Path(run_dir)
    if isinstance(settings, TensorboardSettings):
        return TensorboardLogger(exp_name="", log_dir=str(run_dir))  # event files in run_dir itself
    if isinstance(settings, CSVSettings):
        return CSVLogger(exp_name=CSV_DIR, log_dir=str(run_dir))
    if isinstance(settings, WandbSettings):
        from torchrl.record.loggers import WandbLogger

        return WandbLogger(
            exp_name=run_dir.name,
            save_dir=str(run_dir),
            project=settings.project,
            entity=settings.entity,
            group=settings.group,
            mode=settings.mode,
        )
    raise ValueError(f"config key 'logger.name' names no logger: {settings!r}")


class RunLogger:
    """Everything a training run reports: scalars, the config and images through its logger
    (:func:`make_logger`), and progress on the console, as a bar (TTY) or periodic log lines.

    ``progress``: ``auto`` shows a tqdm bar when stderr is a terminal and log lines otherwise (CI,
    Hydra multirun, ``nohup``); ``bar`` / ``lines`` force one or the other.
    """

    def __init__(
        self,
        run_dir: str | Path,
        settings: LoggerSettings,
        total_frames: int,
        start_frames: int,
        progress: str = "auto",
        log_every: int = 100_000,
    ):
        self.settings = settings
        self.logger = make_logger(settings, run_dir)
        self.flush_secs = getattr(settings, "flush_secs", None)
        self.last_flush = time.monotonic()
        self.hparams: dict[str, Any] | None = None  # flattened config, for TensorBoard's HPARAMS at close
        self.metrics: dict[str, float] = {}  # last value of each hparams metric
        self.last_step = start_frames
        use_bar = progress == "bar" or (progress == "auto" and sys.stderr.isatty())
        self.bar = (
            tqdm(total=total_frames, initial=start_frames, unit="frame", unit_scale=True, dynamic_ncols=True)
            if use_bar
            else None
        )
        self.total = total_frames
        self.log_every = log_every
        self.next_line = start_frames + log_every if log_every else None
        self.start_time = time.perf_counter()
        self.start_frames = start_frames

    def log_config(self, config: dict[str, Any], metrics: tuple[str, ...]) -> None:
        """The resolved config once: as YAML text, and as hyperparameters compared on ``metrics`` (the last
        logged value of each; TensorBoard writes them at :meth:`close`, W&B keeps the config itself)."""
        text = OmegaConf.to_yaml(OmegaConf.create(config))
        if isinstance(self.logger, TensorboardLogger):
            self.logger.experiment.add_text("config", "```\n" + text + "\n```", 0)
            self.hparams = flatten(config)
            self.metrics = {m: float("nan") for m in metrics}
        elif isinstance(self.logger, CSVLogger):
            self.logger.experiment.add_text("config", text)
        else:
            self.logger.log_hparams(config)

    def scalars(self, values: dict[str, float], frames: int) -> None:
        for key, value in values.items():
            self.logger.log_scalar(key, value, step=frames)
            if key in self.metrics:
                self.metrics[key] = float(value)
        self.last_step = max(self.last_step, frames)
        if self.flush_secs is not None and time.monotonic() - self.last_flush >= self.flush_secs:
            self.logger.flush()
            self.last_flush = time.monotonic()

    def image(self, tag: str, image: np.ndarray, frames: int) -> None:
        """An (H, W, 3) uint8 picture, e.g. the rendered eval episode (``eval/episode``)."""
        if isinstance(self.logger, TensorboardLogger):
            self.logger.experiment.add_image(tag, image, frames, dataformats="HWC")
        elif isinstance(self.logger, CSVLogger):
            _save_png(Path(self.logger.experiment.log_dir) / "images" / f"{tag}_{frames}.png", image)
        else:
            import wandb

            self.logger.log_scalar(tag, wandb.Image(image), step=frames)  # W&B logs any media this way

    def progress(self, frames: int, fps: float, success: float | None, eval_success: float | None) -> None:
        """Advance the bar to ``frames``, or write a log line every ``log_every`` frames."""
        succ = "-" if success is None else f"{success:.1%}"
        best = "-" if eval_success is None else f"{eval_success:.1%}"
        if self.bar is not None:
            self.bar.update(frames - self.bar.n)
            self.bar.set_postfix_str(f"fps={fps:,.0f} success={succ} eval={best}", refresh=False)
            return
        if self.next_line is not None and frames >= self.next_line:
            while self.next_line <= frames:
                self.next_line += self.log_every
            self.line(frames, fps, succ, best)

    def line(self, frames: int, fps: float, succ: str, best: str) -> None:
        elapsed = time.perf_counter() - self.start_time
        done = frames - self.start_frames
        eta = (self.total - frames) * elapsed / done if done > 0 else float("nan")
        log.info(
            "frames %d/%d (%.0f%%) | %.0f frames/s | success (recent) %s | eval %s | ETA %s",
            frames, self.total, 100.0 * frames / self.total, fps, succ, best, _hms(eta),
        )  # fmt: skip

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.hparams is not None and isinstance(self.logger, TensorboardLogger):
            metrics = {f"{HPARAMS_RUN}/{k}": v for k, v in self.metrics.items() if not np.isnan(v)}
            self.logger.experiment.add_hparams(
                self.hparams, metrics, run_name=HPARAMS_RUN, global_step=self.last_step
            )
            self.hparams = None
        self.logger.close()


def _save_png(path: Path, image: np.ndarray) -> None:
    """Write ``image`` (H, W, 3) uint8 as a PNG, atomically."""
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        Image.fromarray(np.ascontiguousarray(image)).save(tmp, format="PNG")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _hms(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "?"
    s = int(seconds)
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}"
