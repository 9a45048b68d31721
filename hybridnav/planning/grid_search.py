"""Compiled searches on one flat 4-connected grid at a time (numba, no torch, no TorchRL).

Grids are flat ``row * W + col`` arrays, ``blocked`` bool (H * W,). Neighbours are always tried in the
order up, down, left, right. Every function here is a plain loop compiled with ``nogil=True``, so
several Python threads can run them at once on different worlds (world generation splits its worlds
over threads that way; see :func:`hybridnav.worlds.generate_worlds`).

* :func:`bfs_distances_flat`: BFS distance field from one cell (-1 where not reachable);
  :func:`bfs_distances_padded` is the same search on a padded grid with caller-owned scratch.
* :func:`descend`: the shortest path from a cell to the field's source, stepping to the first neighbour
  one move closer.
* :func:`astar_padded`: A* with the Manhattan heuristic on unit costs, its open list two LIFO stacks (on
  a 4-connected grid a neighbour's f is the parent's f or f + 2, so the open list only ever holds two
  f values). Expansions follow f, so the path is optimal; the LIFO order breaks ties towards the most
  recently opened cell, which walks straight at the target and keeps the expanded set close to the
  path itself. Scratch arrays carry a search id (``stamp``), so consecutive searches need no clearing.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_DR = (-1, 1, 0, 0)  # up, down, left, right
_DC = (0, 0, -1, 1)


@njit(cache=True, nogil=True)
def _pad(blocked, h, w, out, on, off):
    """Write ``blocked`` (H * W,) into ``out`` ((H + 2) * (W + 2),) as ``on`` (blocked) / ``off`` (free),
    with a border of ``on``."""
    wp = w + 2
    out[:wp] = on
    out[(h + 1) * wp :] = on
    for r in range(h):
        base = (r + 1) * wp
        out[base] = on
        out[base + wp - 1] = on
        for c in range(w):
            out[base + 1 + c] = on if blocked[r * w + c] else off


@njit(cache=True, nogil=True)
def pad_grid(blocked, h, w, out):
    """Write ``blocked`` (H * W,) into ``out`` ((H + 2) * (W + 2),) uint8 with a blocked border (1),
    so that neighbours are ``c -/+ (W + 2)`` and ``c -/+ 1`` with no bounds checks."""
    _pad(blocked, h, w, out, 1, 0)


@njit(cache=True, nogil=True, inline="always")
def _visit(seen, queue, n, tail):
    """Append ``n`` to the BFS queue and advance the tail only if it was not seen (branch-free)."""
    un = np.uintp(n)  # unsigned indices: no negative-index wraparound check per access
    fresh = 1 - seen[un]
    seen[un] = 1
    queue[np.uintp(tail)] = n
    return tail + fresh


@njit(cache=True, nogil=True)
def bfs_distances_padded(padded, h, w, source, dist, pdist, queue, level, unpad):
    """Fill ``dist`` (H * W,) with 4-connected moves from ``source`` (-1 where blocked or cut off).

    ``padded`` is the grid as :func:`pad_grid` writes it; ``unpad`` is :func:`unpadded_index` of the
    grid's shape. Scratch: ``pdist`` ((H + 2) * (W + 2),) uint8, ``queue`` (H * W + 4,) int32,
    ``level`` (H * W + 2,) int32. Returns the size of the source's connected component.

    The search runs a wave (all cells at one distance) at a time, branch-free: every neighbour is
    appended to the queue and the tail only advances past the ones not seen yet.
    """
    wp = w + 2
    seen = pdist
    seen[:] = padded
    src = (source // w + 1) * wp + source % w + 1
    seen[src] = 1
    queue[0] = src
    head, tail, d = 0, 1, 0
    while head < tail:
        level[d] = head  # queue[level[d]:level[d + 1]] are the cells at distance d
        end = tail
        for j in range(head, end):
            c = queue[np.uintp(j)]
            tail = _visit(seen, queue, c - wp, tail)
            tail = _visit(seen, queue, c + wp, tail)
            tail = _visit(seen, queue, c - 1, tail)
            tail = _visit(seen, queue, c + 1, tail)
        head = end
        d += 1
    level[d] = tail
    # the queue holds interior cells only: their distances go straight to the unpadded field
    dist[:] = -1
    for k in range(d):
        for j in range(level[k], level[k + 1]):
            dist[np.uintp(unpad[np.uintp(queue[np.uintp(j)])])] = k
    return tail


@njit(cache=True, nogil=True)
def unpadded_index(h, w):
    """((H + 2) * (W + 2),) int32: the unpadded flat cell of every interior cell of a padded grid
    (-1 on the border)."""
    idx = np.full((h + 2) * (w + 2), -1, np.int32)
    for r in range(h):
        for c in range(w):
            idx[(r + 1) * (w + 2) + c + 1] = r * w + c
    return idx


@njit(cache=True, nogil=True)
def bfs_distances_flat(blocked, h, w, source, dist, queue):
    """Fill ``dist`` (H * W,) with 4-connected moves from ``source`` (-1 where blocked or cut off) on
    the unpadded grid; ``queue`` (H * W,) int32 scratch. Returns the size of the component."""
    padded = np.empty((h + 2) * (w + 2), np.uint8)
    pad_grid(blocked, h, w, padded)
    pdist = np.empty((h + 2) * (w + 2), np.uint8)
    unpad = unpadded_index(h, w)
    level = np.zeros(h * w + 2, np.int32)
    big = np.empty(h * w + 4, np.int32)
    n = bfs_distances_padded(padded, h, w, source, dist, pdist, big, level, unpad)
    queue[:] = big[: h * w]
    return n


@njit(cache=True, nogil=True)
def descend(dist, h, w, start, out):
    """Write the shortest path from ``start`` to the source of the distance field ``dist`` into
    ``out[: dist[start] + 1]`` (start first), each step to the first neighbour (up, down, left, right)
    one move closer. Returns the number of cells, 0 when ``start`` is not reachable."""
    d = dist[start]
    if d < 0:
        return 0
    cur = start
    out[0] = cur
    for i in range(1, d + 1):
        r = cur // w
        col = cur - r * w
        want = d - i
        if r > 0 and dist[cur - w] == want:
            cur = cur - w
        elif r < h - 1 and dist[cur + w] == want:
            cur = cur + w
        elif col > 0 and dist[cur - 1] == want:
            cur = cur - 1
        else:
            cur = cur + 1
        out[i] = cur
    return d + 1


OPEN_LIMIT = 2**31 - 1  # the mark of a blocked cell: above every search's marks


@njit(cache=True, nogil=True)
def mark_blocked(blocked, h, w, mark):
    """Initialise the A* marks ((H + 2) * (W + 2),) of the grid ``blocked`` (H * W,), padded as
    :func:`pad_grid` pads it: blocked cells and the border get :data:`OPEN_LIMIT`, free cells -1.
    Searches ``sid`` = 0, 1, ... then share ``mark`` with no clearing in between."""
    _pad(blocked, h, w, mark, OPEN_LIMIT, -1)


@njit(cache=True, nogil=True, inline="always")
def _relax(mark, g, parent, stack, c, n, gn, opened, closer, top_cur, top_nxt):
    """Open ``n`` from ``c`` at cost ``gn`` unless it is blocked, expanded or already as cheap; push it
    on the current stack (same f) when the move is ``closer`` to the target, else on the next one."""
    un = np.uintp(n)  # unsigned indices: no negative-index wraparound check per access
    m = mark[un]
    if m > opened or (m == opened and g[un] <= gn):
        return top_cur, top_nxt
    g[un] = gn
    mark[un] = opened
    parent[un] = c
    if closer:
        stack[np.uintp(top_cur)] = n
        return top_cur + 1, top_nxt
    stack[np.uintp(top_nxt)] = n
    return top_cur, top_nxt + 1


@njit(cache=True, nogil=True)
def astar_padded(mark, rowof, h, w, source, target, sid, g, parent, stack, out):
    """A shortest path from ``source`` to ``target`` (unpadded flat cells) written into ``out``
    (unpadded cells, source first).

    ``mark`` ((H + 2) * (W + 2),) int32 holds the grid and the search state at once (see
    :func:`mark_blocked`): ``2 * sid`` opened, ``2 * sid + 1`` expanded in this search, anything
    larger blocked, anything smaller untouched. ``sid`` must grow from one search to the next on the
    same ``mark``. ``rowof`` ((H + 2) * (W + 2),) int32 is each padded cell's row (no division per
    expansion). Scratch: ``g``, ``parent`` ((H + 2) * (W + 2),) int32; ``stack`` int32 of length
    >= 8 * (H + 2) * (W + 2), two stacks of half that each. Returns the number of cells on the path,
    0 when there is none.
    """
    wp = w + 2
    half = stack.shape[0] // 2
    opened = 2 * sid
    done = opened + 1
    tr = target // w + 1
    tc = target % w + 1
    src = (source // w + 1) * wp + source % w + 1
    tgt = tr * wp + tc
    g[src] = 0
    mark[src] = opened
    parent[src] = -1
    base_cur, base_nxt = 0, half  # the two stacks: [base, top)
    top_cur, top_nxt = 1, half
    stack[0] = src
    found = False
    while True:
        if top_cur == base_cur:
            if top_nxt == base_nxt:
                break
            base_cur, base_nxt = base_nxt, base_cur
            top_cur, top_nxt = top_nxt, base_nxt
        top_cur -= 1
        c = stack[np.uintp(top_cur)]
        uc = np.uintp(c)
        if mark[uc] == done:
            continue
        mark[uc] = done
        if c == tgt:
            found = True
            break
        r = rowof[uc]
        col = c - r * wp
        gn = g[uc] + 1
        # pushed right, left, down, up: the stacks pop up, down, left, right first, the neighbour order of
        # the guidance's descent (so routes, like P_g, take their vertical moves first where they can)
        top_cur, top_nxt = _relax(mark, g, parent, stack, c, c + 1, gn, opened, col < tc, top_cur, top_nxt)
        top_cur, top_nxt = _relax(mark, g, parent, stack, c, c - 1, gn, opened, col > tc, top_cur, top_nxt)
        top_cur, top_nxt = _relax(mark, g, parent, stack, c, c + wp, gn, opened, r < tr, top_cur, top_nxt)
        top_cur, top_nxt = _relax(mark, g, parent, stack, c, c - wp, gn, opened, r > tr, top_cur, top_nxt)
    if not found:
        return 0
    length = g[tgt] + 1
    c = tgt
    for i in range(length - 1, -1, -1):
        r = rowof[np.uintp(c)]
        out[np.uintp(i)] = (r - 1) * w + c - r * wp - 1
        c = parent[np.uintp(c)]
    return length


def padded_rows(h: int, w: int) -> np.ndarray:
    """((H + 2) * (W + 2),) int32: the row of every cell of a padded grid."""
    return np.repeat(np.arange(h + 2, dtype=np.int32), w + 2)


def astar_path(
    blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int]
) -> list[tuple[int, int]] | None:
    """Convenience wrapper: a shortest path on a bool (H, W) map as (row, col) cells, None if none."""
    grid = np.ascontiguousarray(blocked, dtype=np.bool_)
    h, w = grid.shape
    flat = grid.reshape(-1)
    c = h * w
    cp = (h + 2) * (w + 2)
    mark = np.empty(cp, np.int32)
    mark_blocked(flat, h, w, mark)
    g, parent = np.zeros(cp, np.int32), np.zeros(cp, np.int32)
    stack = np.empty(8 * cp, np.int32)
    out = np.empty(c, np.int64)
    s, t = start[0] * w + start[1], goal[0] * w + goal[1]
    if flat[s] or flat[t]:
        return None
    n = astar_padded(mark, padded_rows(h, w), h, w, s, t, 0, g, parent, stack, out)
    return [divmod(int(x), w) for x in out[:n]] if n else None
