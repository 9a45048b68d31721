"""Compose the project's Hydra config from Python, from any working directory.

``hybridnav.compose(["env=dynamic", "guidance=off"])`` returns the same config that
``python train.py env=dynamic guidance=off`` composes (without the ``hydra`` node), and
``hybridnav.compose(["policy=astar_replan"], config_name="eval")`` the one of ``eval.py``.

The config tree is the repository's ``conf/``: read there from a clone or an editable install
(``pip install -e .``), and from the package's copy after a regular install (:mod:`hybridnav.resources`).
Hydra is imported on the first call only, so ``import hybridnav`` stays light.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from hybridnav.resources import shipped_dir

# The version_base of the entry points (train.py, eval.py): Hydra 1.3 defaults, no deprecation warnings.
VERSION_BASE = "1.3"


def find_config_dir() -> Path:
    """The absolute path of the project's Hydra config tree: the installed package's copy, else the clone's.

    A regular install reads ``hybridnav/_data/conf`` (the wheel's copy of the repository's ``conf/``), a
    clone or an editable install the repository's ``conf/`` (:func:`hybridnav.resources.shipped_dir`).

    Raises:
        FileNotFoundError: the tree or its ``config.yaml`` is missing (names the place looked at).
    """
    path = shipped_dir("conf")
    if not (path / "config.yaml").is_file():
        raise FileNotFoundError(f"hybridnav's config tree at {path} has no config.yaml; reinstall hybridnav")
    return path


@contextlib.contextmanager
def _hydra_context(conf: Path) -> Iterator[None]:
    """Initialise Hydra on ``conf`` for the duration of the block, whatever Hydra state is current.

    An already initialised global Hydra (inside a ``@hydra.main`` app, or a caller's own
    ``initialize*`` block) is set aside and restored afterwards, as is Hydra's version base.
    """
    from hydra import initialize_config_dir
    from hydra import version as hydra_version
    from hydra.core.global_hydra import GlobalHydra
    from hydra.initialize import get_gh_backup, restore_gh_from_backup

    backup = get_gh_backup()
    base = hydra_version.VersionBase.instance().getbase()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(conf), version_base=VERSION_BASE):
            yield
    finally:
        restore_gh_from_backup(backup)
        hydra_version.VersionBase.instance().version_base = base


def compose(
    overrides: Sequence[str] | None = None,
    config_name: str = "config",
    config_dir: str | Path | None = None,
) -> Any:
    """Compose ``conf/<config_name>.yaml`` with Hydra command-line ``overrides``.

    Returns an OmegaConf ``DictConfig`` (the ``hydra`` node left out), ready for
    :func:`hybridnav.make_env` or :func:`hybridnav.training.train`. Works from any working directory,
    inside or outside a running Hydra app, any number of times. A bad override (an unknown group
    option, a key that does not exist, a malformed ``key=value``) raises ``ValueError`` naming it.
    """
    from hydra import compose as hydra_compose
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    import hybridnav.config  # noqa: F401  (registers the config schemas with Hydra's ConfigStore)

    if isinstance(overrides, str):
        raise TypeError(f"overrides must be a list of strings such as ['env=dynamic'], not {overrides!r}")
    overrides = list(overrides or [])
    conf = Path(config_dir).resolve() if config_dir is not None else find_config_dir()
    if not conf.is_dir():
        raise FileNotFoundError(f"config_dir {conf} is not a folder")
    try:
        with _hydra_context(conf):
            return hydra_compose(config_name=config_name, overrides=overrides)
    except (HydraException, OmegaConfBaseException) as exc:
        given = f"overrides {overrides}" if overrides else "no overrides"
        raise ValueError(f"cannot compose config '{config_name}' from {conf} with {given}: {exc}") from exc
