"""One BCF step as a single ``torch.compile`` graph, for a control loop that needs every microsecond.

Eager PyTorch pays 1.5-3.5 µs of dispatch per op on a small CPU, and one BCF
action for one observation is about 145 ops (half of them the APF
controller's), so ``act`` is op-bound rather than compute-bound. Compiled,
the elementwise work fuses into a few C++ kernels around the ensemble's
matmuls. The step traced here is :meth:`BCFPolicy.gaussians` itself with
``sync=False`` (the fallback computed by masking instead of a host-synced
branch); the sensor noise is drawn outside the graph, by the prior's own
:meth:`~bcf_trl.priors.base.ControlPrior.sample_noise`, so the random stream
is the eager one. Values match the eager step to float32 rounding
(``tests/test_deploy.py``).

Compiling needs a C++ compiler (inductor's CPU backend) and takes 6-31 s
here (the longest with an empty compile cache), once per process. The controller must be written in torch ops, as the
navigation priors are; one that leaves torch (the Panda's mink QP and numpy
controllers) cannot be traced, and building the step raises ``ConfigError``.

The guards kept (:func:`configuration_guards`) are those on tensors and those on the step's own
Python-level settings (constants and ids reached from it: the fusion rule, the share's spread and
reduction, the gates, whether a novelty detector is set, the ensemble's size): checking the policy's
whole module tree at every call cost a third of the call, and with tensor guards alone every step of a
process shared the first one's graph, whatever its configuration (the code object is the same). Settings
deeper than those guards (the controller's gains, ``sigma_model``) are fixed at compile time; build a new
step after changing them. Weights and buffers changed in place are read at every call.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from tensordict import TensorDict
from tensordict.utils import NestedKey

from bcf_trl.core.exceptions import ConfigError
from bcf_trl.modules.ensemble import EnsembleGaussians
from bcf_trl.modules.policy import BCFGaussians, BCFPolicy
from bcf_trl.priors.base import PriorGaussian

OBSERVATION = "observation"


# Guards on the step's own settings: the sources reached from ``self`` that hold a constant or an object's id.
SETTING_GUARDS = ("CONSTANT_MATCH", "EQUALS_MATCH", "ID_MATCH")


def configuration_guards(entries: list) -> list[bool]:
    """``guard_filter_fn`` of the compiled step: the tensor guards, and the guards on the step's settings."""
    tensors = torch.compiler.keep_tensor_guards_unsafe(entries)
    return [kept or (entry.name.startswith("self") and entry.guard_type in SETTING_GUARDS) for kept, entry in zip(tensors, entries)]


class CompiledBCFStep:
    """``BCFPolicy.gaussians(td, "bcf", noise=..., sync=False)`` compiled for one input shape.

    Args:
        policy: the policy (shared, not copied: trained weights updated in
            place are seen without recompiling).
        sensor_shapes: ``observation`` and the prior's sensors by name, unbatched shapes.

    Raises:
        ConfigError: ``torch.compile`` failed (no C++ compiler, or a controller outside torch).
    """

    def __init__(self, policy: BCFPolicy, sensor_shapes: Mapping[str, tuple[int, ...]]) -> None:
        self._policy = policy
        prior = policy.prior
        self._sensor_keys = list(prior.in_keys)
        self._names = [key[-1] if isinstance(key, tuple) else key for key in self._sensor_keys]
        self._shapes = {name: tuple(sensor_shapes[name]) for name in [OBSERVATION, *self._names]}
        noisy = prior.sigma_model()
        # The order ControlPrior.sample_noise draws in.
        self._noise_keys = [key for key in self._sensor_keys if key in noisy]
        self._info_names: list[str] = []
        # The C++ wrapper calls the kernels without a Python frame each (the step: 479 against 531 µs here).
        self._compiled = torch.compile(
            self._step,
            dynamic=False,
            options={"cpp_wrapper": True, "guard_filter_fn": configuration_guards},
        )
        self._warm_up()

    def _tensordict(self, observation: torch.Tensor, sensors: tuple[torch.Tensor, ...]) -> TensorDict:
        return TensorDict({OBSERVATION: observation, "sensors": dict(zip(self._names, sensors))}, batch_size=[])

    def _step(
        self, observation: torch.Tensor, sensors: tuple[torch.Tensor, ...], noise: tuple[torch.Tensor, ...]
    ) -> tuple[torch.Tensor, ...]:
        td = self._tensordict(observation, sensors)
        out = self._policy.gaussians(td, mode="bcf", noise=dict(zip(self._noise_keys, noise)), sync=False)
        ensemble, prior = out.ensemble, out.prior
        flat = (
            ensemble.ensemble_loc, ensemble.ensemble_scale, ensemble.policy_loc, ensemble.policy_scale,
            ensemble.finite, prior.loc, prior.scale, prior.presquash_loc, prior.presquash_scale,
            out.loc, out.scale, out.prior_share, out.fallback,
        )  # fmt: skip
        return flat + tuple(prior.info[name] for name in sorted(prior.info))

    def _warm_up(self) -> None:
        zeros = [torch.zeros(self._shapes[name]) for name in self._names]
        observation = torch.zeros(self._shapes[OBSERVATION])
        td = self._tensordict(observation, tuple(zeros))
        with torch.inference_mode():
            # An eager pass first: controllers build their constant caches outside the graph.
            eager = self._policy.gaussians(td, mode="bcf", sync=False)
            self._info_names = sorted(eager.prior.info)
            noise = self._policy.prior.sample_noise(td)
            try:
                self._compiled(observation, tuple(zeros), tuple(noise[key] for key in self._noise_keys))
            except Exception as err:  # inductor raises many types; the message names the cause
                controller = type(self._policy.prior.controller).__name__
                first_line = str(err).strip().splitlines()[0] if str(err).strip() else ""
                raise ConfigError(
                    f"compiled: torch.compile failed on the step with the {controller} prior "
                    f"(it needs a controller written in torch ops and a C++ compiler): {type(err).__name__}: {first_line}"
                ) from err

    def __call__(
        self,
        observation: torch.Tensor,
        sensors: Mapping[str, torch.Tensor],
        noise: Mapping[NestedKey, torch.Tensor],
    ) -> BCFGaussians:
        """Every Gaussian of one step (``all_finite`` computed here, with one host sync).

        Runs under ``torch.inference_mode``, the mode the graph was compiled in.
        """
        with torch.inference_mode():
            flat = self._compiled(
                observation,
                tuple(sensors[name] for name in self._names),
                tuple(noise[key] for key in self._noise_keys),
            )
        ens_loc, ens_scale, policy_loc, policy_scale, finite = flat[:5]
        prior_loc, prior_scale, presquash_loc, presquash_scale, loc, scale, share, fallback = flat[5:13]
        info = dict(zip(self._info_names, flat[13:]))
        ensemble = EnsembleGaussians(ens_loc, ens_scale, policy_loc, policy_scale, finite, bool(finite.all()))
        prior = PriorGaussian(prior_loc, prior_scale, info, presquash_loc, presquash_scale)
        return BCFGaussians(ensemble, prior, loc, scale, share, fallback)


__all__ = ["CompiledBCFStep"]
