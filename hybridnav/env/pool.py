"""The world pool of :class:`~hybridnav.env.GridNavEnv`: which world each new episode plays.

Resetting an env copies a world out of a pool generated in bulk (:func:`hybridnav.worlds.generate_worlds`),
so a reset is a gather, not a search. :class:`WorldPool` owns that pool and the seeded order in which its
worlds are drawn; the env owns what it derives from the worlds (its padded grids) and rebuilds it when
:meth:`WorldPool.draw` reports a new pool.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
import torch

from hybridnav.config import WorldSettings, as_range
from hybridnav.env.encoding import PoolEncoding, cat_encodings
from hybridnav.maps.families import map_sampler
from hybridnav.worlds import Worlds, generate_worlds


class WorldPool:
    """The worlds an env plays and the seeded order it plays them in.

    **Generated pools** (``worlds=None``): ``map.pool_size`` worlds at a time from
    :func:`~hybridnav.worlds.generate_worlds`, each pool with its own seed drawn from the env's
    generator ``rng``. Worlds are drawn from a queue, a seeded random permutation of the pool; each of
    ``map.pool_reuse`` passes over the pool has a new permutation, then a fresh pool replaces it.
    With ``map.prefetch`` the next pool's seed is drawn when the current pool arrives, and the pool is
    generated either in a background thread while the current one is played (``map.prefetch_thread``)
    or when it is needed, on ``map.workers`` threads (the compiled searches release the GIL): the same
    worlds either way. Without ``map.prefetch`` a pool's seed is drawn when the pool is needed.

    **A fixed pool** (``worlds`` given: hand-built scenarios, tests, evaluation sets): those worlds,
    played in order and cycling, never replaced; ``rng`` is not drawn from.

    Draws from ``rng``, in order: the first pool's seed (and, with ``map.prefetch``, the second
    pool's), then the queue's permutation; at each new pass a permutation; at each fresh pool its seed
    (with ``map.prefetch``: the seed of the pool after it), then a permutation. So
    ``map.prefetch_thread`` and ``map.workers`` never change the stream; ``map.prefetch`` does. The
    env's own draws (the obstacles') interleave with these, so the env and the pool share ``rng`` and
    a seed gives one stream of worlds and rollouts.

    Attributes (read them, do not assign):
        worlds: the pool's worlds (the current pool, then the in-flight worlds kept by :meth:`draw`).
        size: worlds the queue draws from (the pool itself, without the in-flight copies).
        fixed: True for given worlds.
        generation: pools generated so far (0 for the first; a fixed pool stays at 0).
    """

    def __init__(
        self,
        settings: WorldSettings,
        rng: torch.Generator,
        *,
        height: int,
        width: int,
        num_obstacles: int,
        fixed_map: np.ndarray | None = None,
        device: torch.device | str = "cpu",
        worlds: Worlds | None = None,
        encode: Callable[[Worlds], PoolEncoding] | None = None,
    ):
        self.device = torch.device(device)
        self._encode = encode
        self.height, self.width = height, width
        self.num_obstacles = num_obstacles
        self.fixed = worlds is not None
        self._settings = settings
        self._rng = rng
        self._fixed_map = fixed_map
        self._sampler = map_sampler(settings.map) if fixed_map is None and worlds is None else None
        self._given: Worlds | None = worlds.to(self.device) if worlds is not None else None
        self._executor: ThreadPoolExecutor | None = None  # created on the first prefetch
        # the prefetched next pool and its encoding, being generated
        self._pending: Future[tuple[Worlds, PoolEncoding | None]] | None = None
        self._next_seed: int | None = None  # the next pool's seed, drawn when the current pool arrives
        self._seed: int | None = None  # the current pool's seed (a generated pool)
        self._fresh: Worlds  # the current pool's own worlds
        self._kept: Worlds | None = None  # copies of the in-flight worlds of the pool before
        self._combined: Worlds | None = None  # _fresh then _kept, built when first read
        self.encoding: PoolEncoding | None = None  # encode(worlds), kept in step with them
        self._queue = torch.zeros(0, dtype=torch.int64, device=self.device)  # pool indices, draw order
        self._queue_pos = 0  # next queue entry to draw
        self._passes_left = 0  # passes over this pool after the current one
        self.generation = -1
        self.size = 0
        self.restart()

    # ------------------------------------------------------------------ drawing
    def restart(self) -> None:
        """Start over, as if new (after the env's generator was reseeded): a generated pool drops its
        prefetched pool and the in-flight worlds and generates a fresh first pool; a fixed pool starts
        again from its first world."""
        if self._given is not None:
            if self.generation < 0:
                self._fresh, self._kept, self._combined = self._given, None, None
                self.encoding = self._encode(self._given) if self._encode is not None else None
                self.size = len(self._given)
                self.generation = 0
            self._queue = torch.arange(self.size, device=self.device)
            self._queue_pos = 0
            return
        self.cancel_prefetch()
        self._next_seed = None
        self._install(*self._next_worlds(), None)

    @property
    def worlds(self) -> Worlds:
        """The pool's worlds: the current pool, then the in-flight worlds kept by :meth:`draw`
        (concatenated when first read after a new pool; the env's step reads :attr:`encoding`)."""
        if self._combined is None:
            self._combined = self._fresh if self._kept is None else Worlds.cat(self._fresh, self._kept)
        return self._combined

    def _rows(self, idx: torch.Tensor) -> Worlds:
        """The worlds at pool indices ``idx``, gathered from the current pool and the kept copies
        without building their concatenation."""
        if self._kept is None or self._combined is not None:
            return self.worlds[idx]
        n_fresh = len(self._fresh)
        in_fresh = idx < n_fresh
        if bool(in_fresh.all()):
            return self._fresh[idx]
        if not bool(in_fresh.any()):
            return self._kept[idx - n_fresh]
        order = torch.cat([in_fresh.nonzero().squeeze(1), (~in_fresh).nonzero().squeeze(1)])
        parts = Worlds.cat(self._fresh[idx[in_fresh]], self._kept[idx[~in_fresh] - n_fresh])
        return parts[torch.argsort(order)]

    def draw(self, count: int, in_flight: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The pool indices (count,) long of the next ``count`` episodes' worlds.

        All ``count`` come from one pass over the pool: when the current pass cannot serve them, the
        next pass starts (a new order) or, after ``map.pool_reuse`` passes, a fresh pool replaces this
        one. The worlds ``in_flight`` (n,) long, pool indices of the episodes still running, are then
        kept at the end of the new pool: the second value gives their new indices (n,) (None when the
        pool was not replaced). A fixed pool cycles instead.
        """
        moved = None
        if not self.fixed and self._queue_pos + count > self._queue.numel():
            if self._passes_left > 0:
                self._queue = torch.randperm(self.size, generator=self._rng, device=self.device)
                self._queue_pos = 0
                self._passes_left -= 1
            else:
                moved = self._install(*self._next_worlds(), in_flight)
        pos = self._queue_pos
        self._queue_pos += count
        if pos + count <= self._queue.numel():  # one slice (a fixed pool's queue may wrap around)
            return self._queue[pos : pos + count].clone(), moved
        steps = torch.arange(pos, pos + count, device=self.device)
        return self._queue[steps % self._queue.numel()], moved

    def _install(
        self, fresh: Worlds, encoding: PoolEncoding | None, in_flight: torch.Tensor | None
    ) -> torch.Tensor | None:
        """Make ``fresh`` (encoded as ``encoding``) the pool, in-flight worlds appended, and start its
        first pass. Only the in-flight rows are copied: the worlds' concatenation is built lazily."""
        if in_flight is None:
            self._kept = None
            self.encoding = encoding
            moved = None
        else:
            kept = self._rows(in_flight)
            if encoding is not None:
                encoding = cat_encodings(encoding, self.encoding.take(in_flight))
            self._kept, self.encoding = kept, encoding
            moved = torch.arange(in_flight.numel(), device=self.device) + len(fresh)
        self._fresh, self._combined = fresh, None
        self.size = len(fresh)
        self._queue = torch.randperm(len(fresh), generator=self._rng, device=self.device)
        self._queue_pos = 0
        self._passes_left = self._settings.map.pool_reuse - 1
        self.generation += 1
        return moved

    # ------------------------------------------------------------------ generation
    def _workers(self) -> int:
        """Threads generating a pool: ``map.workers``, or 1 in the background thread, else torch's
        intra-op thread count (a synchronous generation takes the cores torch's step would use)."""
        s = self._settings.map
        if s.workers is not None:
            return s.workers
        return 1 if s.prefetch and s.prefetch_thread else max(1, torch.get_num_threads())

    def _generate(self, seed: int) -> tuple[Worlds, PoolEncoding | None]:
        s = self._settings
        dyn = as_range(s.env.dynamic_density)  # drawn per world when lo < hi
        gen = torch.Generator(device=self.device)
        gen.manual_seed(seed)
        worlds = generate_worlds(
            s.map.pool_size,
            self.num_obstacles,
            gen,
            height=self.height,
            width=self.width,
            density=s.map.static_density if self._fixed_map is None and self._sampler is None else 0.0,
            fixed_map=self._fixed_map,
            sampler=self._sampler,
            obstacle_density=dyn if dyn[0] != dyn[1] else None,
            device=self.device,
            workers=self._workers(),
        )
        return worlds, (self._encode(worlds) if self._encode is not None else None)

    def _pool_seed(self) -> int:
        return int(torch.randint(0, 2**62, (1,), generator=self._rng, device=self.device))

    def _next_worlds(self) -> tuple[Worlds, PoolEncoding | None]:
        """The next pool: the one generated in the background if any, else generated now (from the
        seed drawn for it when the pool before it arrived, with ``map.prefetch``). With
        ``map.prefetch`` the seed of the pool after it is then drawn, and with
        ``map.prefetch_thread`` that pool's generation starts in the background."""
        pending, self._pending = self._pending, None
        # a prefetched pool was generated from _next_seed, drawn when the pool before it arrived
        seed = self._next_seed if self._next_seed is not None else self._pool_seed()
        fresh = pending.result() if pending is not None else self._generate(seed)
        self._seed = seed
        m = self._settings.map
        self._next_seed = self._pool_seed() if m.prefetch else None
        if m.prefetch and m.prefetch_thread:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="hybridnav-worlds")
            self._pending = self._executor.submit(self._generate, self._next_seed)
        return fresh

    # ------------------------------------------------------------------ run state
    def run_state(self) -> dict:
        """What the next draws depend on, as tensors, numbers and plain containers (a checkpoint entry,
        loadable with ``torch.load(weights_only=True)``): the queue and its position, the passes left,
        the seeds of the current and the next pool, and the in-flight worlds kept from earlier pools.
        The current pool itself is not stored: :meth:`load_run_state` generates it again from its seed
        and checks it against a digest. The shared generator ``rng`` is its owner's to store."""
        return {
            "fixed": self.fixed,
            "generation": self.generation,
            "size": self.size,
            "seed": self._seed,
            "next_seed": self._next_seed,
            "queue": self._queue.cpu().clone(),
            "queue_pos": self._queue_pos,
            "passes_left": self._passes_left,
            "kept": None if self._kept is None else _worlds_to_dict(self._kept),
            "digest": _digest(self._fresh),
        }

    def load_run_state(self, state: dict) -> None:
        """Continue from :meth:`run_state` (of a pool with the same settings and, for a fixed pool, the
        same worlds). Raises ``ValueError`` when the pool it describes cannot be rebuilt exactly."""
        if bool(state["fixed"]) != self.fixed:
            kind = "a fixed pool of given worlds" if state["fixed"] else "generated pools"
            raise ValueError(f"the stored world pool is {kind}, this one is not")
        self.cancel_prefetch()
        if not self.fixed:
            self._fresh, encoding = self._generate(int(state["seed"]))
            if self._fresh.start.numel() != int(state["size"]) or _digest(self._fresh) != state["digest"]:
                raise ValueError(
                    f"the world pool of seed {state['seed']} generates other worlds than the stored ones "
                    "(the map generator changed)"
                )
            self._seed = int(state["seed"])
            kept = state["kept"]
            self._kept = None if kept is None else _worlds_from_dict(kept, self.device)
            if self._kept is not None and self._encode is not None:
                encoding = cat_encodings(encoding, self._encode(self._kept))
            self.encoding, self._combined = encoding, None
            self._next_seed = None if state["next_seed"] is None else int(state["next_seed"])
            m = self._settings.map
            if m.prefetch and m.prefetch_thread and self._next_seed is not None:
                if self._executor is None:
                    self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="hybridnav-worlds")
                self._pending = self._executor.submit(self._generate, self._next_seed)
        elif _digest(self._fresh) != state["digest"] or self.size != int(state["size"]):
            raise ValueError("the stored fixed world pool holds other worlds than the given ones")
        self.size = int(state["size"])
        self.generation = int(state["generation"])
        self._queue = state["queue"].to(self.device)
        self._queue_pos = int(state["queue_pos"])
        self._passes_left = int(state["passes_left"])

    def cancel_prefetch(self) -> None:
        """Drop the prefetched pool (a generation already running is let finish, then dropped)."""
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.cancel() or pending.result()

    def close(self) -> None:
        """Drop the prefetched pool and stop the background thread (idempotent)."""
        self.cancel_prefetch()
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None


def _worlds_to_dict(worlds: Worlds) -> dict:
    """``worlds`` as plain CPU tensors, the int64 ones (cells, lengths: every value is < H * W) stored as
    int32 and named in ``"narrowed"``."""
    tensors = worlds.to_dict()
    narrowed = [name for name, value in tensors.items() if value.dtype == torch.int64]
    fields = {k: (v.to(torch.int32) if k in narrowed else v).cpu().clone() for k, v in tensors.items()}
    return {"fields": fields, "narrowed": narrowed}


def _worlds_from_dict(stored: dict, device: torch.device) -> Worlds:
    """The inverse of :func:`_worlds_to_dict`."""
    narrowed = set(stored["narrowed"])
    tensors = {k: (v.to(torch.int64) if k in narrowed else v).to(device) for k, v in stored["fields"].items()}
    return Worlds(**tensors, batch_size=[tensors["start"].shape[0]])


def _digest(worlds: Worlds) -> str:
    """A short fingerprint of a pool (its maps, starts, goals and obstacle routes)."""
    h = hashlib.sha1()
    for t in (worlds.blocked, worlds.start, worlds.goal, worlds.routes):
        h.update(t.cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]
