"""The paper's TensorDict modules: fusion of Gaussians, the ensemble actor, the BCF policy.

They compose into any TorchRL pipeline; :mod:`bcf_trl.priors` supplies the
control prior they fuse with, :mod:`bcf_trl.objectives` the losses that train them.
"""

from bcf_trl.modules.ensemble import (
    EnsembleActor,
    EnsembleGaussians,
    EnsembleLinear,
    EnsembleMLP,
    RandomizedPriorMLP,
    make_actor_network,
    make_ensemble_actor,
    make_ensemble_critic,
)
from bcf_trl.modules.fusion import FusionModule, fuse_gaussians, mixture_moments
from bcf_trl.modules.novelty import ObservationNovelty
from bcf_trl.modules.policy import DEPLOY_MODES, BCFGaussians, BCFPolicy, squash_sample

__all__ = [
    "DEPLOY_MODES",
    "BCFGaussians",
    "BCFPolicy",
    "EnsembleActor",
    "EnsembleGaussians",
    "EnsembleLinear",
    "EnsembleMLP",
    "FusionModule",
    "ObservationNovelty",
    "RandomizedPriorMLP",
    "fuse_gaussians",
    "make_actor_network",
    "make_ensemble_actor",
    "make_ensemble_critic",
    "mixture_moments",
    "squash_sample",
]
