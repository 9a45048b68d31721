"""The grid's symmetries at decision time: one network's scores averaged over mirrored and turned views.

A grid world has no preferred direction: mirror or turn a robot's field of view and the right move turns
with it. :class:`SymmetricScores` wraps a network that scores the five actions (PPO logits or DQN
Q-values) from the observation (B, C, S, S): it scores every view of the observation under a group of
the square's symmetries, maps each view's scores back to the actions of the unturned grid, and returns
their mean. The result is equivariant by construction: turning the input turns the output's actions the
same way, whatever the network learnt. For logits the mean's argmax is that of the mean log-probability
(the views' log-normalisers do not depend on the action), i.e. the views vote as a product of experts.

Groups (``eval.symmetry``):

* ``flips``: the identity, the up-down and the left-right mirror and the half turn (4 views; a
  horizontal shelf stays horizontal);
* ``dihedral``: those and the transpose, the anti-transpose and the quarter turns (8 views).

Free of TorchRL: the same module serves any network with that input and output.
"""

from __future__ import annotations

import torch
from torch import nn

#: (d_row, d_col) of the action ids 0..4, as the env's ``MOVES``: up, down, left, right, idle
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))

#: a view: (flip the rows, flip the columns, transpose first), in the order they apply to the grid
View = tuple[bool, bool, bool]
GROUPS: dict[str, tuple[View, ...]] = {
    "flips": ((False, False, False), (True, False, False), (False, True, False), (True, True, False)),
    "dihedral": tuple((r, c, t) for t in (False, True) for r in (False, True) for c in (False, True)),
}


def view_grid(x: torch.Tensor, view: View) -> torch.Tensor:
    """``x`` (..., S, S) seen in ``view``: transposed first (if set), then its rows and columns flipped."""
    flip_rows, flip_cols, transpose = view
    if transpose:
        x = x.transpose(-1, -2)
    dims = [d for d, f in ((-2, flip_rows), (-1, flip_cols)) if f]
    return x.flip(dims) if dims else x


def view_move(move: tuple[int, int], view: View) -> tuple[int, int]:
    """The (d_row, d_col) that ``move`` becomes in ``view`` (the same order as :func:`view_grid`)."""
    flip_rows, flip_cols, transpose = view
    dr, dc = (move[1], move[0]) if transpose else move
    return (-dr if flip_rows else dr, -dc if flip_cols else dc)


def action_map(view: View) -> list[int]:
    """For each action id a of the unturned grid, the id of the same move in ``view``."""
    return [MOVES.index(view_move(m, view)) for m in MOVES]


class SymmetricScores(nn.Module):
    """``net``'s scores (B, 5) averaged over the views of ``group`` (a key of :data:`GROUPS`).

    Args:
        net: maps observations (B, C, S, S) to action scores (B, 5).
        group: ``"flips"`` or ``"dihedral"``.
    """

    def __init__(self, net: nn.Module, group: str) -> None:
        super().__init__()
        if group not in GROUPS:
            raise ValueError(f"SymmetricScores: group must be one of {sorted(GROUPS)}, got {group!r}")
        self.net, self.group = net, group
        self.views = GROUPS[group]
        self.register_buffer("index", torch.tensor([action_map(v) for v in self.views]), persistent=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        b = obs.shape[0]
        batch = torch.cat([view_grid(obs, v) for v in self.views])  # one forward for all views
        scores = self.net(batch).view(len(self.views), b, -1)  # (V, B, 5), each in its view's actions
        back = scores.gather(2, self.index.unsqueeze(1).expand(-1, b, -1))  # (V, B, 5) unturned actions
        return back.mean(0)
