"""Structured map families: mazes, rooms with doors, warehouse shelves, and a mixture of all of them.

Each family draws ``count`` maps at once into a (count, H, W) bool array (True = blocked), from the
``torch.Generator`` it is given and nothing else. Every map of a family lies on the same H x W canvas;
a map may use only an inner rectangle of it (``size``): the cells around that rectangle are blocked, so
one batched env can play maps of many sizes. Per-world parameters (corridor width, room side, shelf
length, static clutter) are drawn from inclusive ``(lo, hi)`` ranges; a plain number is the range
``(v, v)``.

The layouts follow the MovingAI benchmark families (``maze-*-*-W``, ``room-*-*-K``, ``warehouse-*``):

* **maze**: a perfect maze (one route between any two cells, a randomised depth-first search) carved
  on a lattice of ``corridor`` x ``corridor`` cells separated by 1-cell walls; ``corridor`` is the
  corridor width.
* **rooms**: rooms of side ``room`` (walls every ``room`` cells, so ``room - 1`` free cells inside) with
  ``door``-wide gaps; the doors of a random spanning tree of the rooms keep every room reachable, and
  each remaining wall segment gets a door with probability ``extra_doors``.
* **warehouse**: a free margin of ``margin`` cells around rows of ``shelf_length`` x ``shelf_depth``
  shelf blocks separated by ``aisle``-wide aisles.

``clutter`` blocks each free cell with that probability (per world, drawn from its range) on top of the
layout, so corridors can also be narrowed or cut; worlds are then placed in the goal's connected
component by :func:`hybridnav.worlds.generate_worlds`, so every start/goal pair stays connected.

Nothing here imports TorchRL; :class:`MapSampler` is what the world generator calls, and
:func:`map_sampler` builds it from a checked ``map`` config node.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import torch
from numba import njit

from hybridnav.config import MapSettings, as_range
from hybridnav.maps.random import random_maps, random_maps_ranged

FAMILIES = ("random", "maze", "rooms", "warehouse")
#: a perfect maze's lattice, per world: (y0, x0, corridor, ny, nx), the top-left cell of its first block and
#: the blocks' side and counts (:mod:`hybridnav.planning.lattice`); ny = 0 for any other map
LATTICE_FIELDS = 5
Range = tuple[float, float]


def _uniform(generator: torch.Generator, *shape: int) -> np.ndarray:
    return torch.rand(*shape, generator=generator, dtype=torch.float64, device=generator.device).cpu().numpy()


def _draw_int(u: np.ndarray, rng: Range) -> np.ndarray:
    """Integers uniform in the inclusive range ``rng``, one per uniform ``u``."""
    lo, hi = int(round(rng[0])), int(round(rng[1]))
    return np.minimum(lo + (u * (hi - lo + 1)).astype(np.int64), hi)


def _draw_float(u: np.ndarray, rng: Range) -> np.ndarray:
    return rng[0] + u * (rng[1] - rng[0])


# -------------------------------------------------------------------------------------------- kernels
@njit(cache=True, nogil=True)
def _spanning_tree(ny, nx, u, opened):
    """A random spanning tree of the ny x nx lattice (randomised depth-first search driven by the
    uniforms ``u``), written as ``opened[2 * cell]`` (the wall below the cell) and ``opened[2 * cell + 1]``
    (the wall right of it). Returns the number of uniforms used."""
    n = ny * nx
    visited = np.zeros(n, np.bool_)
    stack = np.empty(n, np.int64)
    nb = np.empty(4, np.int64)
    first = min(int(u[0] * n), n - 1)
    t = 1
    visited[first] = True
    stack[0] = first
    top = 1
    while top > 0:
        cur = stack[top - 1]
        a, b = cur // nx, cur % nx
        m = 0
        if a > 0 and not visited[cur - nx]:
            nb[m] = cur - nx
            m += 1
        if a < ny - 1 and not visited[cur + nx]:
            nb[m] = cur + nx
            m += 1
        if b > 0 and not visited[cur - 1]:
            nb[m] = cur - 1
            m += 1
        if b < nx - 1 and not visited[cur + 1]:
            nb[m] = cur + 1
            m += 1
        if m == 0:
            top -= 1
            continue
        nxt = nb[min(int(u[t] * m), m - 1)]
        t += 1
        if nxt == cur + nx:
            opened[2 * cur] = True
        elif nxt == cur - nx:
            opened[2 * nxt] = True
        elif nxt == cur + 1:
            opened[2 * cur + 1] = True
        else:
            opened[2 * nxt + 1] = True
        visited[nxt] = True
        stack[top] = nxt
        top += 1
    return t


@njit(cache=True, nogil=True)
def _carve_maze(out, oy, ox, hh, ww, corridor, u):
    """Carve a perfect maze into ``out[i]`` (H, W), all blocked on entry, inside the rectangle at
    (oy, ox) of size hh x ww: cells of side corridor[i] on a lattice of pitch corridor[i] + 1, the walls
    of a random spanning tree of the cells opened."""
    for i in range(out.shape[0]):
        c = corridor[i]
        p = c + 1
        ny = (hh[i] - 1) // p
        nx = (ww[i] - 1) // p
        if ny < 1 or nx < 1:
            continue
        y0, x0 = oy[i] + 1, ox[i] + 1
        for a in range(ny):
            for b in range(nx):
                for r in range(c):
                    for q in range(c):
                        out[i, y0 + a * p + r, x0 + b * p + q] = False
        opened = np.zeros(2 * ny * nx, np.bool_)
        _spanning_tree(ny, nx, u[i], opened)
        for a in range(ny):
            for b in range(nx):
                cur = a * nx + b
                if opened[2 * cur]:  # the wall row below the cell, across its columns
                    for q in range(c):
                        out[i, y0 + (a + 1) * p - 1, x0 + b * p + q] = False
                if opened[2 * cur + 1]:  # the wall column right of the cell, across its rows
                    for r in range(c):
                        out[i, y0 + a * p + r, x0 + (b + 1) * p - 1] = False


@njit(cache=True, nogil=True)
def _carve_rooms(out, oy, ox, hh, ww, room, door, extra, u):
    """Rooms of side room[i] (walls every room[i] cells from the rectangle's top-left corner) with
    door[i]-wide gaps: a random spanning tree of doors, plus each other segment with prob extra[i]."""
    for i in range(out.shape[0]):
        k = room[i]
        ny = (hh[i] - 2) // k + 1
        nx = (ww[i] - 2) // k + 1
        y0, x0 = oy[i], ox[i]
        for r in range(hh[i]):
            for q in range(ww[i]):
                out[i, y0 + r, x0 + q] = (r % k == 0) or (q % k == 0)
        opened = np.zeros(2 * ny * nx, np.bool_)  # 2*cell: wall below the room, 2*cell+1: wall right of it
        t = _spanning_tree(ny, nx, u[i], opened)
        # doors: tree segments always, others with probability extra[i]; position uniform in the segment
        d = door[i]
        for a in range(ny):
            for b in range(nx):
                cur = a * nx + b
                for side in range(2):
                    if side == 0 and a == ny - 1:
                        continue
                    if side == 1 and b == nx - 1:
                        continue
                    want = opened[2 * cur + side] or u[i, t] < extra[i]
                    t += 1
                    if side == 0:  # wall row (a+1)*k, columns b*k+1 .. min((b+1)*k, ww)-1
                        lo, hi = b * k + 1, min((b + 1) * k, ww[i])
                    else:
                        lo, hi = a * k + 1, min((a + 1) * k, hh[i])
                    span = hi - lo
                    dw = min(d, span)
                    start = lo + min(int(u[i, t] * (span - dw + 1)), span - dw)
                    t += 1
                    if not want:
                        continue
                    for j in range(start, start + dw):
                        if side == 0:
                            out[i, y0 + (a + 1) * k, x0 + j] = False
                        else:
                            out[i, y0 + j, x0 + (b + 1) * k] = False


@njit(cache=True, nogil=True)
def _carve_warehouse(out, oy, ox, hh, ww, length, depth, aisle, margin):
    """Free rectangle with rows of length x depth shelf blocks separated by aisle-wide aisles, inside a
    free margin of margin[i] cells."""
    for i in range(out.shape[0]):
        y0, x0 = oy[i], ox[i]
        for r in range(hh[i]):
            for q in range(ww[i]):
                out[i, y0 + r, x0 + q] = False
        m, a = margin[i], aisle[i]
        r = m
        while r + depth[i] <= hh[i] - m:
            q = m
            while q + length[i] <= ww[i] - m:
                for dr in range(depth[i]):
                    for dq in range(length[i]):
                        out[i, y0 + r + dr, x0 + q + dq] = True
                q += length[i] + a
            r += depth[i] + a


@njit(cache=True, nogil=True)
def _clutter(out, u, p):
    """Block each free cell of world i whose uniform is below p[i]."""
    n, c = u.shape
    for i in range(n):
        if p[i] <= 0.0:
            continue
        for j in range(c):
            if u[i, j] < p[i]:
                out[i, j] = True


# -------------------------------------------------------------------------------------------- sampler
@dataclass(frozen=True)
class FamilyParams:
    """A family's layout parameters, each an inclusive (lo, hi) range drawn per world."""

    corridor: Range = (2, 2)  #: maze corridor width (MovingAI ``maze-*-*-W``)
    room: Range = (8, 8)  #: rooms: wall pitch (``room-*-*-K``), so room - 1 free cells a side
    door: Range = (1, 1)  #: rooms: door width
    extra_doors: Range = (0.5, 0.5)  #: rooms: probability of a door in a non-tree wall segment
    shelf_length: Range = (10, 10)  #: warehouse: shelf block length (columns)
    shelf_depth: Range = (2, 2)  #: warehouse: shelf block depth (rows)
    aisle: Range = (1, 1)  #: warehouse: aisle width
    margin: Range = (3, 3)  #: warehouse: free band around the shelves


@dataclass(frozen=True)
class MapSampler:
    """Draws ``count`` maps (count, H, W) bool of one family, or of a mixture of families.

    Args:
        family: one of :data:`FAMILIES`, or ``mix``.
        height, width: the canvas.
        density: blocked fraction: for ``random`` the exact share of blocked cells, for the other
            families the clutter probability per free cell; a range is drawn per world.
        params: the layout parameters.
        size: (lo, hi) side of the inner rectangle a map occupies (``None``: the whole canvas); the
            inner height and width are drawn separately, the rectangle's position uniformly.
        weights: ``mix`` only: family -> weight (unnormalised) of each world's family.
        densities: ``mix`` only: family -> density range, overriding ``density`` for that family.
    """

    family: str
    height: int
    width: int
    density: Range = (0.0, 0.0)
    params: FamilyParams = field(default_factory=FamilyParams)
    size: Range | None = None
    weights: Mapping[str, float] | None = None
    densities: Mapping[str, Range] | None = None

    def __call__(self, count: int, generator: torch.Generator) -> np.ndarray:
        return self.draw(count, generator)[0]

    def draw(self, count: int, generator: torch.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The ``count`` maps and their lattices: (count, :data:`LATTICE_FIELDS`) int64, each perfect
        maze's ``(y0, x0, corridor, ny, nx)`` (:mod:`hybridnav.planning.lattice`), zeros for every
        other map (a maze with clutter included). The same draws as :meth:`__call__`."""
        if self.family != "mix":
            return self._family(self.family, count, generator, self.density)
        names = tuple(self.weights)
        w = np.array([self.weights[k] for k in names], dtype=np.float64)
        pick = np.searchsorted(np.cumsum(w / w.sum()), _uniform(generator, count), side="right")
        pick = np.minimum(pick, len(names) - 1)
        out = np.empty((count, self.height, self.width), dtype=np.bool_)
        lattice = np.zeros((count, LATTICE_FIELDS), dtype=np.int64)
        for j, name in enumerate(names):  # one batched call per family
            sel = np.flatnonzero(pick == j)
            dens = (self.densities or {}).get(name, self.density)
            maps, lat = self._family(name, sel.size, generator, dens)
            if sel.size:
                out[sel] = maps
                lattice[sel] = lat
        return out, lattice

    def _rect(self, count: int, generator: torch.Generator) -> tuple[np.ndarray, ...]:
        h, w = self.height, self.width
        if self.size is None:
            z = np.zeros(count, np.int64)
            return z, z.copy(), np.full(count, h, np.int64), np.full(count, w, np.int64)
        u = _uniform(generator, count, 4)
        hh = np.minimum(_draw_int(u[:, 0], self.size), h)
        ww = np.minimum(_draw_int(u[:, 1], self.size), w)
        oy = np.minimum((u[:, 2] * (h - hh + 1)).astype(np.int64), h - hh)
        ox = np.minimum((u[:, 3] * (w - ww + 1)).astype(np.int64), w - ww)
        return oy, ox, hh, ww

    def _family(
        self, name: str, count: int, generator: torch.Generator, density: Range
    ) -> tuple[np.ndarray, np.ndarray]:
        h, w, p = self.height, self.width, self.params
        lattice = np.zeros((count, LATTICE_FIELDS), dtype=np.int64)
        if name == "random" and self.size is None:
            if density[0] == density[1]:
                return random_maps(count, h, w, density[0], generator), lattice
            d = _draw_float(_uniform(generator, count), density)
            return random_maps_ranged(count, h, w, d, generator), lattice
        out = np.ones((count, h, w), dtype=np.bool_)
        if count == 0:
            return out, lattice
        oy, ox, hh, ww = self._rect(count, generator)
        if name == "random":
            for i in range(count):  # the inner rectangle, free, then the clutter below blocks its share
                out[i, oy[i] : oy[i] + hh[i], ox[i] : ox[i] + ww[i]] = False
        elif name == "maze":
            corridor = _draw_int(_uniform(generator, count), p.corridor)
            cells = int(((hh - 1) // (corridor + 1)).max() * ((ww - 1) // (corridor + 1)).max()) + 1
            _carve_maze(out, oy, ox, hh, ww, corridor, _uniform(generator, count, max(cells, 1)))
            pitch = corridor + 1
            lattice[:] = np.stack([oy + 1, ox + 1, corridor, (hh - 1) // pitch, (ww - 1) // pitch], axis=1)
            lattice[(lattice[:, 3] < 1) | (lattice[:, 4] < 1)] = 0  # too small to hold a block: no maze
        elif name == "rooms":
            u = _uniform(generator, count, 3)
            room = _draw_int(u[:, 0], p.room)
            door = _draw_int(u[:, 1], p.door)
            extra = _draw_float(u[:, 2], p.extra_doors)
            rooms = int((((hh - 2) // room + 1) * ((ww - 2) // room + 1)).max())
            _carve_rooms(out, oy, ox, hh, ww, room, door, extra, _uniform(generator, count, 5 * rooms + 1))
        elif name == "warehouse":
            u = _uniform(generator, count, 4)
            length = _draw_int(u[:, 0], p.shelf_length)
            depth = _draw_int(u[:, 1], p.shelf_depth)
            aisle = _draw_int(u[:, 2], p.aisle)
            margin = _draw_int(u[:, 3], p.margin)
            _carve_warehouse(out, oy, ox, hh, ww, length, depth, aisle, margin)
        else:
            raise ValueError(f"unknown map family {name!r} (known: {FAMILIES})")
        if density[1] > 0:
            flat = out.reshape(count, h * w)
            u = _uniform(generator, count, h * w)  # drawn before the probabilities
            clutter = _draw_float(_uniform(generator, count), density)
            _clutter(flat, u, clutter)
            lattice[clutter > 0] = 0  # cluttered corridors: not a perfect maze any more
        return out, lattice


def map_sampler(m: MapSettings) -> MapSampler | None:
    """The map sampler of a generated ``map`` node (checked by :func:`hybridnav.config.world_settings`), or
    None for ``movingai`` and for plain random maps of one density (the world generator's own sampler)."""
    if m.kind == "movingai":
        return None
    density = as_range(m.static_density)
    if m.kind == "random" and m.size is None and density[0] == density[1]:
        return None
    layout = m.layout
    params = FamilyParams(**{k: tuple(getattr(layout, k)) for k in FamilyParams.__dataclass_fields__})
    mix = m.kind == "mix"
    return MapSampler(
        family=m.kind,
        height=m.height,
        width=m.width,
        density=(float(density[0]), float(density[1])),
        params=params,
        size=tuple(m.size) if m.size is not None else None,
        weights=dict(m.mix.weights) if mix else None,
        densities={k: tuple(v) for k, v in m.mix.densities.items()} if mix else None,
    )
