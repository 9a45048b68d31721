"""Readable, filesystem-safe job directory names for Hydra multirun (``hydra.sweep.subdir``)."""

from __future__ import annotations

import hashlib
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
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


def swept_keys(task_overrides: list[str], sweeper_params: dict | None = None) -> set[str]:
    """The keys (or config groups) a multirun varies: those of its sweep overrides (``k=a,b``,
    ``k=range(...)``, ``k=choice(...)``) on the command line and in ``hydra.sweeper.params``."""
    lines = list(task_overrides) + [f"{k}={v}" for k, v in (sweeper_params or {}).items()]
    parsed = OverridesParser.create().parse_overrides(lines)
    return {o.key_or_group for o in parsed if o.is_sweep_override()}


def sweep_job_dirname(num: int | str) -> str:
    """:func:`job_dirname` of the running job's overrides of the keys its multirun varies only
    (e.g. ``3_env.dynamic_density=0.03`` for ``policy=astar env.dynamic_density=0.005,...,0.05``).

    The varied keys come from the multirun's own config, ``<hydra.sweep.dir>/multirun.yaml``, which
    Hydra's sweeper writes before the first job. Without that file every override of the job names it.
    """
    hc = HydraConfig.get()
    job = OverridesParser.create().parse_overrides(list(hc.overrides.task))
    master = Path(hc.sweep.dir) / "multirun.yaml"
    if master.is_file():
        conf = OmegaConf.load(master)
        params = OmegaConf.select(conf, "hydra.sweeper.params")
        params = OmegaConf.to_container(params) if params is not None else None
        varied = swept_keys(list(OmegaConf.select(conf, "hydra.overrides.task") or []), params)
        job = [o for o in job if o.key_or_group in varied]
    return job_dirname(num, ",".join(sorted(str(o.input_line) for o in job)))


def register_resolvers() -> None:
    """Make ``${hybridnav_job_dirname:${hydra:job.num},${hydra:job.override_dirname}}`` and
    ``${hybridnav_sweep_dirname:${hydra:job.num}}`` available."""
    if not OmegaConf.has_resolver("hybridnav_job_dirname"):
        OmegaConf.register_new_resolver("hybridnav_job_dirname", job_dirname)
    if not OmegaConf.has_resolver("hybridnav_sweep_dirname"):
        OmegaConf.register_new_resolver("hybridnav_sweep_dirname", sweep_job_dirname)
