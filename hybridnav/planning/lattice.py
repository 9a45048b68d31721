"""Shortest paths in perfect lattice mazes, searched only along the corridor that can hold them.

A perfect lattice maze (:mod:`hybridnav.maps.families`' ``maze`` with no clutter) is a lattice of
``corridor`` x ``corridor`` free blocks, pitch ``corridor + 1``, whose 1-cell walls are opened along a
spanning tree of the blocks; every free cell lies in a block or in an opened wall (a gap). Between two
cells the blocks a shortest path crosses are those of the tree path between their blocks: leaving that
path means entering a branch and coming back through the same gap, which costs at least two extra moves.

:func:`lattice_route` therefore frees only the blocks and gaps of the tree path and runs the same A*
(:func:`hybridnav.planning.grid_search.astar_padded`) there. The result is the route A* returns on the
whole map, cell for cell: the cells it leaves blocked lie on no shortest path, so they neither set the
parent of a cell that is on one nor change the order in which A* pops the cells on shortest paths (in
order of f, ties by its LIFO stacks); the expanded set shrinks from most of the maze to the corridor.
Search ids fall by one from route to route, so a corridor freed for one search counts as blocked for
every later one and nothing is cleared in between. Nothing here imports torch or TorchRL.

A lattice is given as ``(y0, x0, corridor, ny, nx)``: the top-left cell of block 0 and the lattice's
shape; block ``a * nx + b`` covers rows ``y0 + a * p ..`` and columns ``x0 + b * p ..`` (``p`` the pitch).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hybridnav.planning.grid_search import OPEN_LIMIT, astar_padded

# the rows of a tree array (TREE_ROWS, >= ny * nx) int64, one column per block
PARENT = 0  #: the block's parent (-1 at the root, block 0)
DEPTH = 1  #: its depth (-1: not reached)
TOP = 2  #: the padded cell of its top-left corner
GAP = 3  #: the padded cell where the opened wall to its parent starts
STEP = 4  #: the stride along that wall (1 along a row, W + 2 down a column)
ROW = 5  #: its lattice row
QUEUE = 6  #: scratch
TREE_ROWS = 7

FIRST_SID = 2**29  #: the first search id on a fresh :func:`blocked_marks` array (ids fall from here)


@njit(cache=True, nogil=True, inline="always")
def _reach(tree, tail, x, y, d, gap, step):
    tree[DEPTH, y] = d
    tree[PARENT, y] = x
    tree[GAP, y] = gap
    tree[STEP, y] = step
    tree[QUEUE, tail] = y
    return tail + 1


@njit(cache=True, nogil=True)
def lattice_tree(blocked, w, lattice, tree):
    """Root the maze's spanning tree at block 0, read from the opened walls of ``blocked`` (H * W,),
    into ``tree`` (:data:`TREE_ROWS`, >= ny * nx) int64 (see :data:`PARENT` ...). Blocks the open walls
    do not reach keep depth -1."""
    y0, x0, corridor, ny, nx = lattice[0], lattice[1], lattice[2], lattice[3], lattice[4]
    p = corridor + 1
    wp = w + 2
    x = 0
    for a in range(ny):
        for b in range(nx):
            tree[TOP, x] = (y0 + a * p + 1) * wp + x0 + b * p + 1
            tree[ROW, x] = a
            tree[DEPTH, x] = -1
            x += 1
    tree[PARENT, 0] = -1
    tree[DEPTH, 0] = 0
    tree[QUEUE, 0] = 0
    head, tail = 0, 1
    while head < tail:
        x = tree[QUEUE, head]
        head += 1
        a = tree[ROW, x]
        b = x - a * nx
        top = tree[TOP, x]
        r = y0 + a * p  # the top-left cell's row: its unpadded index is top - 2 * r - wp - 1
        u = top - 2 * r - wp - 1
        d = tree[DEPTH, x] + 1
        if a > 0 and not blocked[u - w] and tree[DEPTH, x - nx] < 0:
            tail = _reach(tree, tail, x, x - nx, d, top - wp, 1)
        if a < ny - 1 and not blocked[u + corridor * w] and tree[DEPTH, x + nx] < 0:
            tail = _reach(tree, tail, x, x + nx, d, top + corridor * wp, 1)
        if b > 0 and not blocked[u - 1] and tree[DEPTH, x - 1] < 0:
            tail = _reach(tree, tail, x, x - 1, d, top - 1, wp)
        if b < nx - 1 and not blocked[u + corridor] and tree[DEPTH, x + 1] < 0:
            tail = _reach(tree, tail, x, x + 1, d, top + corridor, wp)


@njit(cache=True, nogil=True, inline="always")
def _set_block(mark, tree, corridor, wp, x, value):
    top = tree[TOP, x]
    for r in range(corridor):
        base = top + r * wp
        for q in range(corridor):
            mark[np.uintp(base + q)] = value


@njit(cache=True, nogil=True, inline="always")
def _set_gap(mark, tree, corridor, x, value):
    """The opened wall between block ``x`` and its parent."""
    gap, step = tree[GAP, x], tree[STEP, x]
    for k in range(corridor):
        mark[np.uintp(gap + k * step)] = value


@njit(cache=True, nogil=True, inline="always")
def _endpoint(cell, w, lattice):
    """The block holding a free ``cell`` and -1, or the two blocks of the gap it lies in."""
    y0, x0, corridor, nx = lattice[0], lattice[1], lattice[2], lattice[4]
    p = corridor + 1
    row = cell // w
    r = row - y0
    q = cell - row * w - x0
    a = r // p
    b = q // p
    x = a * nx + b
    if r - a * p < corridor and q - b * p < corridor:
        return x, -1
    if r - a * p == corridor:
        return x, x + nx
    return x, x + 1


@njit(cache=True, nogil=True, inline="always")
def _set_up(mark, tree, corridor, wp, x, value):
    """Set block ``x`` and the gap to its parent to ``value``; return the parent."""
    _set_block(mark, tree, corridor, wp, x, value)
    _set_gap(mark, tree, corridor, x, value)
    return tree[PARENT, x]


@njit(cache=True, nogil=True)
def _set_corridor(mark, tree, corridor, wp, u, v, value):
    """Set the blocks and gaps of the tree path from block ``u`` to block ``v`` to ``value``."""
    du, dv = tree[DEPTH, u], tree[DEPTH, v]
    while du > dv:
        u = _set_up(mark, tree, corridor, wp, u, value)
        du -= 1
    while dv > du:
        v = _set_up(mark, tree, corridor, wp, v, value)
        dv -= 1
    while u != v:
        u = _set_up(mark, tree, corridor, wp, u, value)
        v = _set_up(mark, tree, corridor, wp, v, value)
    _set_block(mark, tree, corridor, wp, u, value)


@njit(cache=True, nogil=True, inline="always")
def _set_end(mark, tree, corridor, wp, x, y, value):
    """A gap endpoint between blocks ``x`` (on the tree path) and ``y``: the gap and block ``y``."""
    if y < 0:
        return
    _set_block(mark, tree, corridor, wp, y, value)
    _set_gap(mark, tree, corridor, y if tree[PARENT, y] == x else x, value)


@njit(cache=True, nogil=True)
def lattice_route(mark, rowof, h, w, lattice, tree, source, target, sid, g, par, stack, out):
    """:func:`hybridnav.planning.grid_search.astar_padded`'s path from ``source`` to ``target`` on a
    perfect lattice maze, searched along the tree path's corridor only.

    ``lattice`` is the maze's ``(y0, x0, corridor, ny, nx)``, ``tree`` its :func:`lattice_tree`. The
    corridor's cells of ``mark`` ((H + 2) * (W + 2),) int32 are set to ``2 * sid - 1`` (free for search
    ``sid``) and the search runs with ``sid``; every other cell must hold more than ``2 * sid + 1``
    (blocked): :data:`OPEN_LIMIT`, or what a search with a larger ``sid`` left. So consecutive routes, on
    one map or on the next, share ``mark`` with no clearing as long as ``sid`` falls by one from each to
    the next (see :func:`blocked_marks`). ``g``, ``par``, ``stack``, ``out`` as for ``astar_padded``.
    Returns the number of cells on the path, 0 when the tree does not connect the two cells.
    """
    corridor = lattice[2]
    wp = w + 2
    s1, s2 = _endpoint(source, w, lattice)
    t1, t2 = _endpoint(target, w, lattice)
    if tree[DEPTH, s1] < 0 or tree[DEPTH, t1] < 0:
        return 0
    free = 2 * sid - 1
    _set_corridor(mark, tree, corridor, wp, s1, t1, free)
    _set_end(mark, tree, corridor, wp, s1, s2, free)
    _set_end(mark, tree, corridor, wp, t1, t2, free)
    return astar_padded(mark, rowof, h, w, source, target, sid, g, par, stack, out)


@njit(cache=True, nogil=True)
def blocked_marks(h, w):
    """A ``mark`` array for :func:`lattice_route`: every padded cell blocked, for search ids from
    :data:`FIRST_SID` down to 1."""
    return np.full((h + 2) * (w + 2), OPEN_LIMIT, np.int32)


@njit(cache=True, nogil=True)
def tree_array(h, w):
    """A ``tree`` array for :func:`lattice_tree` on an H x W map (room for any lattice on it)."""
    return np.empty((TREE_ROWS, h * w), np.int64)
