"""Flat cells and (row, col): the one conversion, for Python ints, numpy arrays and torch tensors alike.

A cell of an H x W map is stored flat as ``row * W + col`` (worlds, the env, its state view, the
evaluation); :func:`cell_to_rc` and :func:`rc_to_cell` convert between the two. Both are plain operator
arithmetic (``//``, ``%``, ``*``, ``+``), so they work elementwise on whatever they are given and keep its
type, dtype and device; this module imports neither numpy nor torch. Stack the pair where an ``(..., 2)``
array is wanted: ``np.stack(cell_to_rc(cells, w), -1)``, ``torch.stack(cell_to_rc(cells, w), -1)``.

Compiled kernels (:mod:`hybridnav.planning.grid_search`, the ``@njit`` functions of
:mod:`hybridnav.worlds`) and the env's per-step arithmetic spell the same formula out inline.
"""

from __future__ import annotations

from typing import Any


def cell_to_rc(cell: Any, width: int) -> tuple[Any, Any]:
    """``(row, col)`` of flat cell(s) on a map ``width`` columns wide: ``(cell // width, cell % width)``.

    Args:
        cell: an int, or an integer numpy array / torch tensor of any shape.
        width: W, the map's number of columns.

    Returns:
        ``(row, col)``, each of the same kind and shape as ``cell``.
    """
    return cell // width, cell % width


def rc_to_cell(row: Any, col: Any, width: int) -> Any:
    """Flat cell(s) ``row * width + col`` of ``(row, col)`` on a map ``width`` columns wide.

    Args:
        row, col: ints, or integer numpy arrays / torch tensors of one (broadcastable) shape.
        width: W, the map's number of columns.
    """
    return row * width + col
