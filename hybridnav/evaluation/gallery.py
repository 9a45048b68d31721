"""A gallery of the map families: a grid of seeded example maps, one row per family, as a PNG.

``python -m hybridnav.evaluation.gallery docs/figures/map_families.png`` draws the maps that the
``map=<family>`` options generate (their default settings, seed 0), and a row of ``map=mix``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from hybridnav.compose import compose  # noqa: E402
from hybridnav.config import world_settings  # noqa: E402
from hybridnav.files import write_atomic  # noqa: E402
from hybridnav.maps.families import MapSampler, map_sampler  # noqa: E402

FAMILIES = ("random", "maze", "rooms", "warehouse", "mix")


def draw_gallery(path: str | Path, per_family: int = 4, seed: int = 0) -> Path:
    """Draw ``per_family`` maps of each family (rows) into the PNG ``path``; returns the path."""
    fig, axes = plt.subplots(len(FAMILIES), per_family, figsize=(2.2 * per_family, 2.2 * len(FAMILIES)))
    for row, family in enumerate(FAMILIES):
        m = world_settings(compose([f"map={family}"])).map
        # plain random maps have no sampler (the world generator draws them): the same draw as one
        sampler = map_sampler(m) or MapSampler("random", m.height, m.width, density=(m.static_density,) * 2)
        maps = sampler(per_family, torch.Generator().manual_seed(seed))
        for col in range(per_family):
            ax = axes[row, col]
            ax.imshow(maps[col], cmap="gray_r", interpolation="nearest", vmin=0, vmax=1.6)
            ax.set_xticks([])
            ax.set_yticks([])
            if col == 0:
                ax.set_ylabel(f"map={family}", fontsize=11)
    fig.suptitle("hybridnav map families (blocked cells dark; default settings, seed 0)", fontsize=11)
    fig.tight_layout()
    path = Path(path)

    def write(tmp: Path) -> None:
        fig.savefig(tmp, dpi=80, format="png")

    write_atomic(path, write)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", default="docs/figures/map_families.png")
    parser.add_argument("--per-family", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(draw_gallery(args.out, args.per_family, args.seed))


if __name__ == "__main__":
    main()
