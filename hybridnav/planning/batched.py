"""Batched shortest paths on many grids at once (torch, no TorchRL).

Breadth-first search from a source cell, run for M grids in parallel on bit-packed rows: each row is
stored as ``ceil((W + 2) / 63)`` int64 words holding 63 cells each (bit 63 stays clear, so right
shifts are logical). Grids get a one-cell blocked border, so neighbours never leave the array. One
BFS wave is a handful of shifts, ORs and ANDs on an (M, H + 2, Wd) tensor: a 50 x 50 grid costs 52
words per wave instead of 2500 bytes.

The frontier of every wave is kept, so a shortest path from any cell back to the source is read off by
stepping to a neighbour in the previous wave. With 4-connected unit costs this is an optimal path, the
same length as A* with the Manhattan heuristic returns (``tests/test_planning_batched.py`` checks it
against :func:`hybridnav.planning.astar`). Neighbours are tried in the order up, down, left, right.

Public functions take and return flat cell indices ``row * W + col`` of the unpadded grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

BITS = 63  # cells per int64 word; bit 63 unused so values stay non-negative
CHECK_EVERY = 4  # waves between (synchronising) checks for the stop condition


def num_words(width: int) -> int:
    return (width + BITS - 1) // BITS


def pack(grid: torch.Tensor) -> torch.Tensor:
    """Pack a bool grid (M, H, W) into int64 words (M, H, ceil(W / 63))."""
    m, h, w = grid.shape
    wd = num_words(w)
    out = torch.zeros(m, h, wd, dtype=torch.int64, device=grid.device)
    bits = grid.to(torch.int64)
    for j in range(wd):  # one pass per word: shift each cell to its bit and add (distinct bits)
        cols = bits[..., j * BITS : (j + 1) * BITS]
        shifts = torch.arange(cols.shape[-1], dtype=torch.int64, device=grid.device)
        out[..., j] = (cols << shifts).sum(-1)
    return out


def unpack(words: torch.Tensor, width: int) -> torch.Tensor:
    """Inverse of :func:`pack`: (M, H, Wd) int64 -> (M, H, W) bool."""
    m, h, wd = words.shape
    shifts = torch.arange(BITS, dtype=torch.int64, device=words.device)
    bits = (words.unsqueeze(-1) >> shifts) & 1
    return bits.view(m, h, wd * BITS)[..., :width].bool()


@dataclass
class PackedGrids:
    """M grids with a blocked border, bit-packed: ``words`` (M, H + 2, Wd) int64, 1 = free."""

    words: torch.Tensor
    height: int
    width: int

    @staticmethod
    def from_free(free: torch.Tensor) -> PackedGrids:
        """From a bool grid (M, H, W), True where passable."""
        m, h, w = free.shape
        padded = torch.zeros(m, h + 2, w + 2, dtype=torch.bool, device=free.device)
        padded[:, 1:-1, 1:-1] = free
        return PackedGrids(pack(padded), h, w)

    def repeat_each(self, k: int) -> PackedGrids:
        """Each grid k times in a row (M * k grids), e.g. one per obstacle of a world."""
        m, hp, wd = self.words.shape
        words = self.words.unsqueeze(1).expand(m, k, hp, wd).reshape(m * k, hp, wd)
        return PackedGrids(words, self.height, self.width)

    def take(self, idx: torch.Tensor) -> PackedGrids:
        """The grids at indices ``idx`` (n,) long."""
        return PackedGrids(self.words[idx], self.height, self.width)

    def to_padded(self, cell: torch.Tensor) -> torch.Tensor:
        return (cell // self.width + 1) * (self.width + 2) + cell % self.width + 1

    def from_padded(self, cell: torch.Tensor) -> torch.Tensor:
        return (cell // (self.width + 2) - 1) * self.width + cell % (self.width + 2) - 1


def _word_index(cell: torch.Tensor, wp: int, wd: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(word offset within a grid, bit) of padded flat cells."""
    c = cell % wp
    return (cell // wp) * wd + c // BITS, c % BITS


def _dilate(x: torch.Tensor, out: torch.Tensor, tmp: torch.Tensor) -> torch.Tensor:
    """4-neighbourhood of the set ``x`` (M, Hp, Wd), plus ``x`` itself, written into ``out``
    (``tmp`` is scratch of the same shape; no allocation in the BFS loop)."""
    torch.bitwise_left_shift(x, 1, out=out)
    out |= torch.bitwise_right_shift(x, 1, out=tmp)
    out |= x
    if x.shape[-1] > 1:  # carries across words
        out[..., 1:] |= (x[..., :-1] >> (BITS - 1)) & 1
        out[..., :-1] |= (x[..., 1:] & 1) << (BITS - 1)
    out[:, 1:] |= x[:, :-1]
    out[:, :-1] |= x[:, 1:]
    return out


def _bfs(
    grids: PackedGrids,
    source: torch.Tensor,
    targets: torch.Tensor | None = None,
    workspace: list[torch.Tensor] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Waves (D, M, Hp, Wd) from ``source`` (M,) unpadded cells, and the reached set (M, Hp, Wd).

    Wave ``d`` holds the cells at distance exactly ``d``. The search runs until the frontier is empty
    everywhere or, with ``targets``, until every target has been reached. ``workspace`` (a list
    holding one flat int64 buffer, grown as needed) lets consecutive searches reuse the wave memory
    instead of faulting in fresh pages each time; the returned waves then alias it.
    """
    free = grids.words
    m, hp, wd = free.shape
    wp = grids.width + 2
    src = grids.to_padded(source)
    word, bit = _word_index(src, wp, wd)
    frontier = torch.zeros_like(free)
    frontier.view(m, -1).scatter_(1, word.unsqueeze(1), (torch.ones_like(bit) << bit).unsqueeze(1))
    frontier &= free
    avail = free & ~frontier  # free and not reached yet
    cap = 2 * (grids.height + grids.width) + 8
    waves = _buffer(workspace, cap * m * hp * wd, free.device).view(cap, m, hp, wd)
    waves[0] = frontier
    out, tmp = torch.empty_like(free), torch.empty_like(free)
    if targets is not None:
        t_word, t_bit = _word_index(grids.to_padded(targets), wp, wd)
        t_flat = avail.view(m, -1)
    d = 0
    limit = grids.height * grids.width
    while d < limit:
        d += 1
        if d >= waves.shape[0]:  # grow the buffer
            waves = torch.cat([waves, torch.empty_like(waves)])
            if workspace is not None:
                workspace[0] = waves.view(-1)
        frontier = torch.bitwise_and(_dilate(frontier, out, tmp), avail, out=waves[d])
        avail ^= frontier
        if d % CHECK_EVERY == 0:
            if targets is not None:
                still = ((t_flat.gather(1, t_word.unsqueeze(1)).squeeze(1) >> t_bit) & 1).bool()
                if not bool(still.any()):  # every target left "avail": reached (or never free)
                    break
            if not bool(frontier.any()):
                break
    waves = waves[: d + 1]
    return waves, free & ~avail


def _buffer(workspace: list[torch.Tensor] | None, numel: int, device: torch.device) -> torch.Tensor:
    if workspace is None:
        return torch.empty(numel, dtype=torch.int64, device=device)
    if not workspace or workspace[0].numel() < numel:
        workspace[:] = [torch.empty(numel, dtype=torch.int64, device=device)]
    return workspace[0][:numel]


def _distance(waves: torch.Tensor, grids: PackedGrids, cell: torch.Tensor) -> torch.Tensor:
    """Distance (M,) of unpadded cells from the source, -1 where not reached."""
    d_total, m, hp, wd = waves.shape
    word, bit = _word_index(grids.to_padded(cell), grids.width + 2, wd)
    flat = waves.view(d_total, m * hp * wd)
    idx = (torch.arange(m, device=cell.device) * (hp * wd) + word).unsqueeze(0).expand(d_total, m)
    hits = ((flat.gather(1, idx) >> bit) & 1).bool()  # (D, M)
    dist = hits.to(torch.int64).argmax(0)
    return torch.where(hits.any(0), dist, -1)


def _descend(
    waves: torch.Tensor, grids: PackedGrids, start: torch.Tensor, dist: torch.Tensor
) -> torch.Tensor:
    """Shortest paths (M, max dist + 1) of unpadded cells from ``start`` to the source, padded with it.

    Each step looks at the four neighbours (up, down, left, right) in the previous wave and moves to
    the first one found; a fifth candidate, the cell itself, is always "found", so a finished path
    (or an unreachable start, ``dist`` 0) stays put.
    """
    d_total, m, hp, wd = waves.shape
    dev = start.device
    flat = waves.view(-1)
    d_rows = torch.tensor([-1, 1, 0, 0, 0], device=dev)
    d_cols = torch.tensor([0, 0, -1, 1, 0], device=dev)
    grid_base = (torch.arange(m, device=dev) * (hp * wd)).unsqueeze(1)
    lmax = int(dist.max()) + 1 if m else 1
    row = (start // grids.width + 1).unsqueeze(1)  # (M, 1) padded coordinates
    col = (start % grids.width + 1).unsqueeze(1)
    rows = torch.empty(m, lmax, dtype=torch.int64, device=dev)
    cols = torch.empty(m, lmax, dtype=torch.int64, device=dev)
    rows[:, :1], cols[:, :1] = row, col
    for t in range(1, lmax):
        d = (dist - t).clamp(min=0).unsqueeze(1)  # wave of the next cell
        nr, nc = row + d_rows, col + d_cols  # (M, 5)
        if wd == 1:
            word, bit = nr, nc
        else:
            word, bit = nr * wd + nc // BITS, nc % BITS
        found = ((flat[d * (m * hp * wd) + grid_base + word] >> bit) & 1).bool()
        found[:, 4] = True  # the cell itself: the fallback
        pick = found.to(torch.int8).argmax(1, keepdim=True)  # first neighbour found, else stay
        row, col = nr.gather(1, pick), nc.gather(1, pick)
        rows[:, t : t + 1], cols[:, t : t + 1] = row, col
    return (rows - 1) * grids.width + cols - 1


def bfs_waves(free: torch.Tensor, source: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Waves of a full BFS on bool grids ``free`` (M, H, W) from ``source`` (M,).

    Returns ``(waves, reached)``, unpadded and packed: waves (D, M, H, Wd) with wave ``d`` the cells at
    distance exactly ``d``, reached (M, H, Wd) the source's connected component.
    """
    grids = PackedGrids.from_free(free)
    waves, reached = _bfs(grids, source)
    return _unpad_words(waves, grids), _unpad_words(reached, grids)


def reachable(grids: PackedGrids, source: torch.Tensor) -> torch.Tensor:
    """(M, H * W) bool: the connected component of ``source`` (M,) on each grid."""
    _, reached = _bfs(grids, source)
    return unpack(reached, grids.width + 2)[:, 1:-1, 1:-1].reshape(reached.shape[0], -1)


def _unpad_words(words: torch.Tensor, grids: PackedGrids) -> torch.Tensor:
    lead = words.shape[:-2]
    flat = words.reshape(-1, *words.shape[-2:])
    cells = unpack(flat, grids.width + 2)[:, 1:-1, 1:-1]
    return pack(cells).view(*lead, grids.height, -1)


def shortest_paths_packed(
    grids: PackedGrids,
    start: torch.Tensor,
    goal: torch.Tensor,
    workspace: list[torch.Tensor] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Like :func:`shortest_paths` on already packed grids; returns ``(paths, moves)``, moves -1
    where no path exists. ``workspace``: see :func:`_bfs`."""
    waves, _ = _bfs(grids, goal, targets=start, workspace=workspace)
    dist = _distance(waves, grids, start)
    paths = _descend(waves, grids, start, dist.clamp(min=0))
    return paths, dist


def shortest_paths(
    free: torch.Tensor, start: torch.Tensor, goal: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Shortest 4-connected paths from ``start`` to ``goal`` on each of M bool grids (M, H, W).

    Returns ``(paths, length)``: paths (M, Lmax) long flat cells from start to goal (padded with the
    goal), length (M,) long number of cells on the path (moves + 1), 0 where no path exists.
    """
    paths, dist = shortest_paths_packed(PackedGrids.from_free(free), start, goal)
    return paths, torch.where(dist >= 0, dist + 1, torch.zeros_like(dist))


def distance_field(grids: PackedGrids, source: torch.Tensor) -> torch.Tensor:
    """(M, H, W) BFS distance of every cell from ``source`` (M,), -1 where not reachable.

    One full BFS, as :func:`reachable` runs. The waves hold disjoint bits, so bit ``k`` of every
    cell's distance is one packed plane, the OR of the waves ``d`` with bit ``k`` set; the planes are
    unpacked a byte at a time through a (256, 8) table. int16 when every distance fits, else int32.
    """
    waves, reached = _bfs(grids, source)
    d_total, m, hp, wd = waves.shape
    nbits = max(1, (d_total - 1).bit_length())
    planes = torch.zeros(nbits + 1, m, hp, wd, dtype=torch.int64, device=source.device)
    for d in range(1, d_total):
        for k in range(nbits):
            if d >> k & 1:
                planes[k] |= waves[d]
    planes[nbits] = ~reached  # one more plane: the cells never reached
    dtype = torch.int16 if d_total < 2**15 else torch.int32
    dev = source.device
    table = ((torch.arange(256, device=dev).unsqueeze(1) >> torch.arange(8, device=dev)) & 1).to(dtype)
    byte = planes.view(torch.uint8).view(nbits + 1, -1).to(torch.int64)  # (K + 1, M * Hp * Wd * 8)
    dist = table.index_select(0, byte[0])  # (M * Hp * Wd * 8, 8): bit 0 of each cell's distance
    for k in range(1, nbits):
        dist += (table << k).index_select(0, byte[k])
    dist.masked_fill_(table.index_select(0, byte[nbits]).bool(), -1)
    # bit 63 of each word is unused: cells are the first 63 bits of each 64
    dist = dist.view(m, hp, wd, 64)[..., :BITS].reshape(m, hp, wd * BITS)[:, 1:-1, 1 : grids.width + 1]
    return dist.contiguous()
