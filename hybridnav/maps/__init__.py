"""Grid maps: MovingAI benchmark loader and ASCII helper."""

from hybridnav.maps.movingai import load_movingai, parse_ascii_map

__all__ = ["load_movingai", "parse_ascii_map"]
