"""The cell scorer PPO learns in `learn.py --design cells`: one small convolution scores every cell.

A press is a choice among the pooled map's cells (a softmax over them), and each cell's score is
read from the maps around it, so that "press beside a felt bead" is one local rule. Needs torch.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

__all__ = ["CellPolicy", "CellScorer", "load_scores"]

# Channels of the scorer's hidden maps: a few local detectors (felt here, unsure here, pressed
# near here) are what the acquisition functions read; more would only slow the updates here.
CHANNELS = 16
# The maps a scorer reads, those of its observation space in this order (a coverage design's
# ``unseen`` last, so that the designs before it load as they were trained).
MAPS = ("probability", "variance", "unseen")


class CellScorer(BaseFeaturesExtractor):
    """Per cell, a score from the 9 x 9 cells around it (about 45 mm); and the critic's summary.

    Input channels: the probability map, the variance map (over its bound), ``unseen`` where the
    observation has it, and the share of the budget pressed so far (a constant map). Two
    convolutions (5 x 5, then 3 x 3 dilated by 2: 4 cells each side, a pooled cell being about
    5 mm) and a 1 x 1 score. The output is the cells' scores (``rows * cols``), then the hidden
    maps' means and the budget share, which `CellPolicy` hands to the actor and the critic.
    """

    def __init__(self, observation_space: spaces.Dict) -> None:
        rows, cols = observation_space["probability"].shape
        self.cells = int(rows * cols)
        self.budget = int(observation_space["presses"].n) - 1
        super().__init__(observation_space, features_dim=self.cells + CHANNELS + 1)
        self.maps = [name for name in MAPS if name in observation_space.spaces]
        self.body = nn.Sequential(
            nn.Conv2d(len(self.maps) + 1, CHANNELS, 5, padding=2),
            nn.ReLU(),
            nn.Conv2d(CHANNELS, CHANNELS, 3, padding=2, dilation=2),
            nn.ReLU(),
        )
        self.score = nn.Conv2d(CHANNELS, 1, 1)

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        """``(batch, cells + CHANNELS + 1)``: scores, hidden means, budget share."""
        probability = observations["probability"]
        # SB3 hands a Discrete observation over one-hot, (batch, 1, n) or (batch, n).
        one_hot = observations["presses"].flatten(start_dim=1)
        steps = torch.arange(self.budget + 1, dtype=probability.dtype)
        share = (one_hot * steps).sum(dim=1) / self.budget
        phase = share[:, None, None].expand_as(probability)
        maps = [observations[name] for name in self.maps]
        hidden = self.body(torch.stack([*maps, phase], dim=1))
        scores = self.score(hidden).flatten(start_dim=1)
        return torch.cat([scores, hidden.mean(dim=(2, 3)), share[:, None]], dim=1)


class _Split(nn.Module):
    """The actor takes the scores as its logits; the critic a small layer over the summary."""

    def __init__(self, cells: int, summary: int) -> None:
        super().__init__()
        self.cells = cells
        self.latent_dim_pi = cells
        self.latent_dim_vf = 64
        self.critic = nn.Sequential(nn.Linear(summary, 64), nn.Tanh())

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        return features[:, : self.cells]

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        return self.critic(features[:, self.cells :])


class CellPolicy(ActorCriticPolicy):
    """PPO's actor-critic whose action logits are `CellScorer`'s scores, one per cell.

    SB3 would put a dense layer from the latent to the logits (``action_net``); here it is the
    identity, so that no weight ties one cell's score to the map far away. The score layer starts
    near zero (SB3's gain 0.01 for an action layer): the first presses are uniform over the cells.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("features_extractor_class", CellScorer)
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        extractor = self.features_extractor
        assert isinstance(extractor, CellScorer)
        self.mlp_extractor = _Split(extractor.cells, CHANNELS + 1)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        self.action_net = nn.Identity()
        extractor = self.features_extractor
        assert isinstance(extractor, CellScorer)
        nn.init.orthogonal_(extractor.score.weight, gain=0.01)
        nn.init.zeros_(extractor.score.bias)
        self.optimizer = self.optimizer_class(
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )


def load_scores(path: str) -> Any:
    """``features -> (cells,) logits`` of a `CellPolicy` file that `learn.py train` saved."""
    torch.set_num_threads(1)
    network = CellPolicy.load(path, device="cpu")
    network.set_training_mode(False)

    def scores(observation: dict[str, Any]) -> np.ndarray:
        tensor, _ = network.obs_to_tensor(observation)
        with torch.no_grad():
            return network.get_distribution(tensor).distribution.logits.numpy()[0]

    return scores
