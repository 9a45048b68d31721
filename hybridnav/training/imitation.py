"""Imitation warm start (``train.imitation``): behaviour cloning of a batched expert, then DAgger.

Round 0 lets the expert drive the batched env and records (observation, expert action) pairs. Every
later round lets the *learner* drive (half the envs greedy, half sampling from its softmax, so the data
covers the states the greedy policy reaches and their neighbours) while the expert labels each state
(DAgger: Ross et al., 2011). After each round the learner is trained by cross-entropy on all the data
gathered so far. PPO then starts from these weights.

The experts (:mod:`hybridnav.experts`) are tensor programs over the whole batch, so labelling costs
about as much as stepping the env. Observations are stored as ``int8`` (twice the value: with the
default values every observation value is a multiple of 0.5 in [-1, 2]; other ``fov.moving_value``
settings must be multiples of 0.5 too), 1,350 bytes per state for the paper's FOV.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import replace

import torch
from torch import nn

from hybridnav.config import ImitationSettings, WorldSettings
from hybridnav.env import GridNavEnv
from hybridnav.experts import EXPERTS, expert_actions
from hybridnav.models.actors import masked_scores

log = logging.getLogger("hybridnav.train")

#: Added to the run's seed for the imitation worlds (disjoint from training and eval worlds).
IMITATION_SEED_OFFSET = 20_000


def check_storable(moving_value: float) -> None:
    """Observations are stored as int8 halves: ``fov.moving_value`` must be a multiple of 0.5 in [-60, 60]
    (checked by :func:`hybridnav.training.config.run_settings` before any work when ``train.imitation`` is
    set)."""
    if moving_value * 2 != round(moving_value * 2) or abs(moving_value) > 60:
        raise ValueError(
            f"config key 'fov.moving_value' must be a multiple of 0.5 in [-60, 60] for train.imitation "
            f"(observations are stored as int8 halves), got {moving_value!r}"
        )


@torch.no_grad()
def _collect(
    env: GridNavEnv,
    expert: str,
    learner: nn.Module | None,
    frames: int,
    generator: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None, dict[str, float]]:
    """``frames`` labelled states: (obs int8 (M, C, S, S), labels (M,) long, masks (M, 5) bool or None)."""
    n = env.num_envs
    steps = -(-frames // n)
    obs_buf, lab_buf, mask_buf = [], [], []
    agree = torch.zeros((), dtype=torch.int64)
    episodes = successes = 0
    greedy_half = torch.arange(n, device=env.device) < n // 2
    td = env.reset()
    for _ in range(steps):
        obs = td.get("observation")
        mask = td.get("action_mask", None)
        label = expert_actions(expert, env, td)
        if learner is None:
            action = label
        else:
            logits = masked_scores(learner(obs), mask)
            sampled = torch.multinomial(torch.softmax(logits, -1), 1, generator=generator).squeeze(1)
            action = torch.where(greedy_half, logits.argmax(-1), sampled)
            agree += (action == label).sum()
        obs_buf.append((obs * 2).to(torch.int8))
        lab_buf.append(label)
        if mask is not None:
            mask_buf.append(mask.clone())
        td.set("action", action)
        out, td = env.step_and_maybe_reset(td)
        done = out.get(("next", "done")).reshape(n)
        episodes += int(done.sum())
        successes += int(out.get(("next", "success")).reshape(n)[done].sum())
    stats = {
        "episodes": float(episodes),
        "success_rate": successes / max(episodes, 1),
        "learner_agreement": float(agree) / (steps * n) if learner is not None else 1.0,
    }
    masks = torch.cat(mask_buf) if mask_buf else None
    return torch.cat(obs_buf), torch.cat(lab_buf), masks, stats


def _fit(
    net: nn.Module,
    optimizer: torch.optim.Optimizer,
    obs: torch.Tensor,
    labels: torch.Tensor,
    masks: torch.Tensor | None,
    epochs: int,
    minibatch: int,
    generator: torch.Generator,
) -> dict[str, float]:
    """Cross-entropy epochs over the data; returns the last epoch's mean loss and accuracy."""
    m = labels.shape[0]
    loss_sum = torch.zeros(())
    hits = torch.zeros((), dtype=torch.int64)
    for _ in range(epochs):
        order = torch.randperm(m, generator=generator, device=labels.device)
        loss_sum.zero_()
        hits.zero_()
        for i in range(0, m, minibatch):
            idx = order[i : i + minibatch]
            x = obs[idx].float().mul_(0.5)
            logits = masked_scores(net(x), None if masks is None else masks[idx])
            loss = nn.functional.cross_entropy(logits, labels[idx])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            loss_sum += loss.detach() * idx.numel()
            hits += (logits.detach().argmax(-1) == labels[idx]).sum()
    return {"loss": float(loss_sum) / m, "accuracy": float(hits) / m}


def warm_start(
    net: nn.Module,
    expert: str,
    settings: ImitationSettings,
    world: WorldSettings,
    seed: int,
    device: torch.device,
    log_fn: Callable[[dict[str, float], int], None] | None = None,
) -> dict[str, float]:
    """Train ``net`` (the actor's logits network) to imitate ``expert``; returns the final round's stats.

    Args:
        net: maps observations (B, 2 * N_t, S, S) to logits (B, 5); trained in place.
        expert: a name from :data:`EXPERTS`.
        settings: the ``imitation`` node.
        world: the env settings of the run (the same observation, masks and worlds distribution).
        seed: the run's seed; imitation worlds use ``seed + IMITATION_SEED_OFFSET``.
        log_fn: called with ``({"imitation/...": value}, round)`` after each round.
    """
    if expert not in EXPERTS:
        raise ValueError(
            f"config key 'train.imitation' must be null or one of {list(EXPERTS)}, got {expert!r}"
        )
    check_storable(world.fov.moving_value)
    env_world = replace(world, seed=seed + IMITATION_SEED_OFFSET)
    if settings.dynamic_density is not None:  # denser traffic: more near encounters per labelled state
        env_world = replace(env_world, env=replace(world.env, dynamic_density=settings.dynamic_density))
    env = GridNavEnv(env_world, num_envs=settings.num_envs, device=device)
    generator = torch.Generator(device=device)
    generator.manual_seed(seed + IMITATION_SEED_OFFSET)
    optimizer = torch.optim.Adam(net.parameters(), lr=settings.lr)
    data_obs, data_lab, data_mask = [], [], []
    stats: dict[str, float] = {}
    try:
        for r in range(settings.rounds):
            tick = time.perf_counter()
            net.eval()
            obs, lab, mask, cstats = _collect(
                env, expert, None if r == 0 else net, settings.frames_per_round, generator
            )
            data_obs.append(obs)
            data_lab.append(lab)
            if mask is not None:
                data_mask.append(mask)
            all_obs, all_lab = torch.cat(data_obs), torch.cat(data_lab)
            all_mask = torch.cat(data_mask) if data_mask else None
            t_collect = time.perf_counter() - tick
            net.train()
            fit = _fit(
                net,
                optimizer,
                all_obs,
                all_lab,
                all_mask,
                settings.epochs,
                settings.minibatch_size,
                generator,
            )
            stats = {
                "imitation/loss": fit["loss"],
                "imitation/accuracy": fit["accuracy"],
                "imitation/rollout_success_rate": cstats["success_rate"],
                "imitation/learner_agreement": cstats["learner_agreement"],
                "imitation/states": float(all_lab.shape[0]),
                "imitation/collect_seconds": t_collect,
                "imitation/fit_seconds": time.perf_counter() - tick - t_collect,
            }
            log.info(
                "imitation round %d/%d (%s drives): %d states, rollout success %.1f%%, accuracy %.3f, "
                "%.0f s collect + %.0f s fit",
                r + 1, settings.rounds, "expert" if r == 0 else "learner", all_lab.shape[0],
                100 * cstats["success_rate"], fit["accuracy"], stats["imitation/collect_seconds"],
                stats["imitation/fit_seconds"],
            )  # fmt: skip
            if log_fn is not None:
                log_fn(stats, r)
    finally:
        env.close()
    net.eval()
    return stats
