"""Grid maps: MovingAI benchmark loader, ASCII helper, flat cell <-> (row, col)."""

from hybridnav.maps.cells import cell_to_rc, rc_to_cell
from hybridnav.maps.movingai import load_movingai, parse_ascii_map

__all__ = ["cell_to_rc", "load_movingai", "parse_ascii_map", "rc_to_cell"]
