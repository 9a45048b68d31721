"""What a run reports: TensorBoard scalars/text/images and console feedback (bar or log lines)."""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf
from torch.utils.tensorboard import SummaryWriter
from torch.utils.tensorboard.summary import hparams
from tqdm import tqdm

from hybridnav.training.config import LoggerSettings

log = logging.getLogger("hybridnav.train")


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


class Monitor:
    """TensorBoard event files in ``run_dir`` and a progress bar (TTY) or periodic log lines.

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
        self.writer = SummaryWriter(log_dir=str(run_dir), flush_secs=settings.flush_secs)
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
        """The resolved config once: as YAML text and as hparams (against ``metrics``)."""
        text = OmegaConf.to_yaml(OmegaConf.create(config))
        self.writer.add_text("config", "```\n" + text + "\n```", 0)
        exp, ssi, sei = hparams(flatten(config), {m: 0.0 for m in metrics})
        fw = self.writer._get_file_writer()
        for summary in (exp, ssi, sei):
            fw.add_summary(summary)

    def scalars(self, values: dict[str, float], frames: int) -> None:
        for key, value in values.items():
            self.writer.add_scalar(key, value, frames)

    def image(self, tag: str, image: np.ndarray, frames: int) -> None:
        self.writer.add_image(tag, image, frames, dataformats="HWC")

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
        self.writer.flush()
        self.writer.close()


def _hms(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "?"
    s = int(seconds)
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}"
