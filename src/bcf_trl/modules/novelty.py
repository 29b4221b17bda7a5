"""How unlike the states the policy learned on an observation is: a detector that does not come from the ensemble.

On navigation no signal of the ensemble tells the unseen arenas from the training ones (AUROC 0.55 at best,
docs/studies/confidence.md), yet the observation itself does: a laser scan of an unfamiliar layout lies farther
from every scan of the training arenas. :class:`ObservationNovelty` keeps a reference set of observations from
the training distribution (BCF's calibration rollouts, ``bcf_trl.trainers.calibration.calibrate_novelty``),
standardised per feature by the set's own mean and std, and scores a new observation by its Euclidean distance to
the nearest reference state in those units. ``gate`` maps the distance to ``[0, 1]`` with the piecewise-linear
gate of :func:`bcf_trl.modules.fusion.gate_share`: 0 (familiar) at or below ``low``, 1 (novel) at or above
``high``; the thresholds are quantiles of the reference states' own leave-one-episode-out distances, so
"novel" means "farther from the training states than they are from one another".

``BCFPolicy`` reads the gate to choose which spread of the ensemble decides the prior's share (see its
``novelty`` argument): in familiar states the members' disagreement about the executed action, in novel ones the
paper's mixture.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import nn

from bcf_trl.core.exceptions import ConfigError
from bcf_trl.modules.fusion import check_share_gate, gate_share

# The smallest per-feature std the standardisation divides by: a feature constant over the reference set
# (e.g. a laser bin that never saw an obstacle) still counts, in units of 1e-3 of its scale.
MIN_FEATURE_STD = 1e-3
# Reference states compared at once: bounds the distance matrix of a batch to a few MB.
CHUNK = 4096


def nearest_distance(points: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """Euclidean distance of each row of ``points`` ``[B, D]`` to its nearest row of ``reference`` ``[N, D]`` (``[B]``)."""
    best = torch.full(points.shape[:1], float("inf"), dtype=points.dtype, device=points.device)
    for start in range(0, reference.shape[0], CHUNK):
        block = reference[start : start + CHUNK].to(points.dtype)
        # Differences, not the |x|^2 + |y|^2 - 2 x.y expansion: a state of the reference is at distance 0, not 1e-4.
        best = torch.minimum(best, torch.cdist(points, block, compute_mode="donot_use_mm_for_euclid_dist").amin(-1))
    return best


class ObservationNovelty(nn.Module):
    """The standardised nearest-neighbour distance of an observation to a reference set, and its gate.

    Args:
        reference: ``[N, D]`` observations of the training distribution (raw, not standardised).
        gate: ``(low, high)`` distances, ``0 <= low < high``: the gate is 0 at or below ``low``, 1 at or above ``high``.
        mean, std: the standardisation (default: the reference's own mean and std, the std floored at
            :data:`MIN_FEATURE_STD`).
    """

    def __init__(
        self,
        reference: torch.Tensor,
        gate: Sequence[float],
        mean: torch.Tensor | None = None,
        std: torch.Tensor | None = None,
    ) -> None:
        super().__init__()
        if reference.ndim != 2 or reference.shape[0] < 2:
            raise ConfigError(f"novelty: the reference must be [N >= 2, D] observations, got shape {tuple(reference.shape)}")
        if not bool(torch.isfinite(reference).all()):
            raise ConfigError("novelty: the reference observations must be finite")
        checked = check_share_gate(gate, "novelty gate")
        if checked is None:
            raise ConfigError("novelty gate: expected [low, high], got None")
        reference = reference.float()
        mean = reference.mean(0) if mean is None else mean.float()
        std = reference.std(0).clamp_min(MIN_FEATURE_STD) if std is None else std.float()
        if mean.shape != reference.shape[1:] or std.shape != reference.shape[1:] or not bool((std > 0).all()):
            raise ConfigError(f"novelty: mean and std must be [{reference.shape[1]}] with std > 0")
        self.register_buffer("mean", mean)
        self.register_buffer("std", std)
        self.register_buffer("reference", (reference - mean) / std)
        self.low, self.high = float(checked[0]), float(checked[1])

    def distance(self, observation: torch.Tensor) -> torch.Tensor:
        """``[*batch, 1]``: the standardised distance of each observation ``[*batch, D]`` to its nearest reference state."""
        if observation.shape[-1] != self.reference.shape[-1]:
            raise ConfigError(f"novelty: observations have {observation.shape[-1]} features, the reference {self.reference.shape[-1]}")
        flat = ((observation.to(self.mean.dtype) - self.mean) / self.std).reshape(-1, self.reference.shape[-1])
        return nearest_distance(flat, self.reference).reshape(*observation.shape[:-1], 1)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        """``[*batch, 1]`` in ``[0, 1]``: 0 where the observation is familiar, 1 where it is novel. A non-finite
        observation is novel (the policy's own fallback handles it)."""
        novel = gate_share(self.distance(observation), self.low, self.high)
        return torch.where(torch.isfinite(novel), novel, torch.ones_like(novel))

    def record(self) -> dict[str, Any]:
        """What a checkpoint or deploy file keeps of it: tensors and two floats (:meth:`from_record` rebuilds it)."""
        return {
            "reference": (self.reference * self.std + self.mean).detach().cpu().clone(),
            "mean": self.mean.detach().cpu().clone(),
            "std": self.std.detach().cpu().clone(),
            "gate": [self.low, self.high],
        }

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> ObservationNovelty:
        """The detector of :meth:`record`'s mapping (``reference``, ``mean``, ``std``, ``gate``)."""
        missing = [key for key in ("reference", "mean", "std", "gate") if key not in record]
        if missing:
            raise ConfigError(f"novelty: the record lacks {missing}")
        return cls(record["reference"], record["gate"], record["mean"], record["std"])


def leave_one_episode_out(observations: torch.Tensor, episode: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """``[N]``: each state's standardised distance to the nearest state of another episode (consecutive states of
    one episode are near copies of each other, so the state's own episode would always be nearest)."""
    z = (observations.double() - mean.double()) / std.double()
    out = torch.empty(z.shape[0], dtype=torch.float64)
    for e in episode.unique():
        mine = episode == e
        if bool(mine.all()):
            raise ConfigError("novelty: the calibration needs states of at least two episodes")
        out[mine] = nearest_distance(z[mine], z[~mine])
    return out


__all__ = ["CHUNK", "MIN_FEATURE_STD", "ObservationNovelty", "leave_one_episode_out", "nearest_distance"]
