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
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf
from torch.utils.tensorboard import SummaryWriter
from torchrl.record.loggers import CSVLogger, Logger, TensorboardLogger
from tqdm import tqdm

from hybridnav.config import CSVSettings, LoggerSettings, TensorboardSettings, WandbSettings, flatten
from hybridnav.files import write_atomic

log = logging.getLogger("hybridnav.train")

#: Subdirectory of the run directory for ``logger=csv`` (``<run>/csv/scalars/...``).
CSV_DIR = "csv"
#: Subdirectory of the run directory for TensorBoard's hyperparameter summary (``<run>/hparams``).
HPARAMS_RUN = "hparams"


class _ContinuedTensorboardLogger(TensorboardLogger):
    """A :class:`~torchrl.record.loggers.TensorboardLogger` that continues the event stream of its
    directory at step ``purge_step``: its new event file starts with TensorBoard's restart marker, so
    readers drop the events of earlier files at steps ``>= purge_step`` (``SummaryWriter(purge_step)``)."""

    def __init__(self, log_dir: str, purge_step: int) -> None:
        self._purge_step = purge_step
        super().__init__(exp_name="", log_dir=log_dir)

    def _create_experiment(self) -> SummaryWriter:
        return SummaryWriter(log_dir=os.path.join(self.log_dir, self.exp_name), purge_step=self._purge_step)


def _drop_csv_rows_after(scalars_dir: Path, step: int) -> None:
    """Rewrite each ``<tag>.csv`` under ``scalars_dir`` without its rows past ``step`` (atomically)."""
    for path in sorted(scalars_dir.rglob("*.csv")):
        lines = path.read_text().splitlines(keepends=True)
        kept = [line for line in lines if line.strip() and int(line.split(",", 1)[0]) <= step]
        if len(kept) != len(lines):
            _write_text(path, "".join(kept))


def has_logs(run_dir: str | Path) -> bool:
    """Whether ``run_dir`` already holds the logs of a run (TensorBoard event files or the CSV folder)."""
    run_dir = Path(run_dir)
    return any(run_dir.glob("events.out.tfevents.*")) or (run_dir / CSV_DIR).is_dir()


def make_logger(settings: LoggerSettings, run_dir: str | Path, continue_after: int | None = None) -> Logger:
    """The ``torchrl.record.loggers`` logger that ``settings`` (the ``logger`` group) names, writing under
    ``run_dir``.

    ``continue_after``: the run continues in place from a checkpoint at that frame; what the directory
    holds at later steps (logged after the checkpoint, before the run stopped) is dropped, so the
    resumed run's points replace it: TensorBoard readers purge those events, CSV rows are removed.
    """
    run_dir = Path(run_dir)
    if isinstance(settings, TensorboardSettings):
        if continue_after is not None:
            return _ContinuedTensorboardLogger(str(run_dir), continue_after + 1)
        return TensorboardLogger(exp_name="", log_dir=str(run_dir))  # event files in run_dir itself
    if isinstance(settings, CSVSettings):
        if continue_after is not None:
            _drop_csv_rows_after(run_dir / CSV_DIR / "scalars", continue_after)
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

    ``in_place``: the run continues the logs already in ``run_dir`` from ``start_frames`` (see
    :func:`make_logger`); the config text is not logged again, and the hyperparameter summary written
    at :meth:`close` replaces the earlier one.
    """

    def __init__(
        self,
        run_dir: str | Path,
        settings: LoggerSettings,
        total_frames: int,
        start_frames: int,
        progress: str = "auto",
        log_every: int = 100_000,
        in_place: bool = False,
    ):
        self.settings = settings
        self.run_dir = Path(run_dir)
        self.in_place = in_place
        self.logger = make_logger(settings, run_dir, start_frames if in_place else None)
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
            if not self.in_place:  # a run continued in place has it at step 0 already
                self.logger.experiment.add_text("config", "```\n" + text + "\n```", 0)
            self.hparams = flatten(config)
            self.metrics = {m: float("nan") for m in metrics}
        elif isinstance(self.logger, CSVLogger):
            if not self.in_place:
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

    def flush(self) -> None:
        """Write everything logged so far to disk (before a checkpoint: a run continued from it then
        finds every point up to the checkpoint's frame, even after a hard kill)."""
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
            for old in (self.run_dir / HPARAMS_RUN).glob("events.out.tfevents.*"):
                old.unlink()  # one summary per run directory: the whole run's, written last
            self.logger.experiment.add_hparams(
                self.hparams, metrics, run_name=HPARAMS_RUN, global_step=self.last_step
            )
            self.hparams = None
        self.logger.close()


def _write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    write_atomic(path, lambda tmp: tmp.write_text(text))


def _save_png(path: Path, image: np.ndarray) -> None:
    """Write ``image`` (H, W, 3) uint8 as a PNG, atomically."""
    from PIL import Image

    write_atomic(path, lambda tmp: Image.fromarray(np.ascontiguousarray(image)).save(tmp, format="PNG"))


def _hms(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "?"
    s = int(seconds)
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}"
