"""Readable, filesystem-safe job directory names for Hydra multirun (``hydra.sweep.subdir``)."""

from __future__ import annotations

import hashlib

from omegaconf import OmegaConf

MAX_NAME = 120


def job_dirname(num: int | str, overrides: str) -> str:
    """``<job number>_<key=value,...>``; ``/`` becomes ``-``, and a long name is cut and suffixed with
    a short hash of the full overrides so it stays unique and under the filesystem's name limit."""
    name = f"{num}_{overrides}".replace("/", "-") if overrides else str(num)
    if len(name) > MAX_NAME:
        digest = hashlib.sha1(overrides.encode()).hexdigest()[:8]
        name = f"{name[: MAX_NAME - 9]}~{digest}"
    return name


def register_resolvers() -> None:
    """Make ``${hybridnav_job_dirname:${hydra:job.num},${hydra:job.override_dirname}}`` available."""
    if not OmegaConf.has_resolver("hybridnav_job_dirname"):
        OmegaConf.register_new_resolver("hybridnav_job_dirname", job_dirname)
