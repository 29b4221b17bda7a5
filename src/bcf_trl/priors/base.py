"""Control priors: a deterministic controller turned into a Gaussian over actions.

A *controller* is any batched, deterministic function of sensor entries that
returns an action in [-1, 1]. :class:`ControlPrior` propagates sensor noise
through it by Monte-Carlo sampling: it tiles the sensors N times, perturbs the
noisy ones with N(0, sigma_model^2), calls the controller once on the
[N, *batch] tensordict and summarises the N actions by their mean and standard
deviation, floored at sigma_d so that the prior never collapses to a point.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple, Protocol, Union, runtime_checkable

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from bcf_trl.core.exceptions import ConfigError
from bcf_trl.priors.space import PRIOR_SPACES, prior_presquash_gaussian
from bcf_trl.priors.validity import flag_invalid_samples, nonfinite_sensors

ControllerOutput = Union[torch.Tensor, tuple[torch.Tensor, Mapping[str, torch.Tensor]]]
ScaleLike = Union[float, Sequence[float], torch.Tensor]


@runtime_checkable
class Controller(Protocol):
    """A deterministic, batched controller psi(sensors) -> action in [-1, 1].

    Attributes:
        in_keys: the tensordict entries it reads (``("sensors", ...)`` keys).
        noise_keys: the subset of ``in_keys`` that carry sensor noise.
        action_dim: size of the action it returns.

    Calling it on a tensordict of any batch shape returns a tensor of shape
    ``[*batch, action_dim]`` with finite entries in [-1, 1], or a tuple of that
    tensor and a mapping of per-sample diagnostics (each ``[*batch]``), such as
    an IK solver's "no solution" flag.
    """

    in_keys: list[NestedKey]
    noise_keys: list[NestedKey]
    action_dim: int

    def __call__(self, sensors: TensorDictBase) -> ControllerOutput: ...



def split_controller_output(output: ControllerOutput) -> tuple[torch.Tensor, Mapping[str, torch.Tensor]]:
    """Returns (action, diagnostics) from whatever a controller returned."""
    if isinstance(output, tuple):
        action, info = output
        return action, info
    return output, {}


def _as_positive_tensor(name: str, value: ScaleLike, allow_zero: bool) -> torch.Tensor:
    tensor = torch.as_tensor(value, dtype=torch.float32)
    if not torch.isfinite(tensor).all():
        raise ConfigError(f"{name}: must be finite, got {value!r}")
    bad = tensor < 0 if allow_zero else tensor <= 0
    if bad.any():
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name}: must be {bound}, got {value!r}")
    return tensor


def _cast_like(tensor: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    # .to() costs a dispatch even when it has nothing to do; this runs every step.
    if tensor.dtype == like.dtype and tensor.device == like.device:
        return tensor
    return tensor.to(like)


class PriorGaussian(NamedTuple):
    """The control prior's Gaussian.

    Attributes:
        loc, scale: ``[*batch, act]`` the mean action (in [-1, 1]) and its std
            floored at sigma_d, in action units.
        info: the controller's diagnostics reduced over the samples (flags
            OR-ed, numbers averaged).
        presquash_loc, presquash_scale: ``[*batch, act]`` the same Gaussian in
            the space where it is fused with the policy (``ControlPrior.space``).
    """

    loc: torch.Tensor
    scale: torch.Tensor
    info: dict[str, torch.Tensor]
    presquash_loc: torch.Tensor
    presquash_scale: torch.Tensor

    def write(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Sets ``prior_loc``, ``prior_scale``, ``prior_presquash_loc``, ``prior_presquash_scale``
        and ``("prior_info", name)`` for each diagnostic."""
        tensordict.set("prior_loc", self.loc)
        tensordict.set("prior_scale", self.scale)
        tensordict.set("prior_presquash_loc", self.presquash_loc)
        tensordict.set("prior_presquash_scale", self.presquash_scale)
        for name, value in self.info.items():
            tensordict.set(("prior_info", name), value)
        return tensordict


class ControlPrior(TensorDictModuleBase):
    """Turns a deterministic controller into a Gaussian by Monte-Carlo sampling.

    Args:
        controller: the deterministic controller.
        sigma_d: floor of the prior's standard deviation, a scalar or one value
            per action dimension (> 0).
        sigma_model: standard deviation of the sensor noise: a scalar for all
            noisy sensors, or a mapping from sensor key to a scalar or a tensor
            broadcastable to that sensor's last dimension (>= 0).
        num_samples: N, the number of Monte-Carlo samples (>= 1).
        generator: optional torch generator for the sensor noise.
        space: where the Gaussian is fused with the policy, one of
            ``bcf_trl.priors.space.PRIOR_SPACES`` (see ``prior_presquash_gaussian``);
            ``sigma_d`` is always in action units.

    Reads ``controller.in_keys``; writes ``prior_loc`` and ``prior_scale`` (action
    units), ``prior_presquash_loc`` and ``prior_presquash_scale`` (fusion space) and
    ``("prior_info", name)`` for the controller's diagnostics (boolean flags are
    OR-ed over the samples, numbers averaged) and for ``invalid``: True where a
    sample's action or the sensors it read were NaN or inf; the Gaussian there
    is a finite placeholder (mean 0, std sigma_d) that must not be acted on.
    """

    def __init__(
        self,
        controller: Controller,
        sigma_d: ScaleLike,
        sigma_model: ScaleLike | Mapping[NestedKey, ScaleLike] = 0.0,
        num_samples: int = 32,
        generator: torch.Generator | None = None,
        space: str = "atanh_mean",
    ) -> None:
        super().__init__()
        if space not in PRIOR_SPACES:
            raise ConfigError(f"prior_space: unknown value {space!r}; choose one of {list(PRIOR_SPACES)}")
        self.space = space
        if not isinstance(num_samples, int) or isinstance(num_samples, bool) or num_samples < 1:
            raise ConfigError(f"mc_samples: must be an integer >= 1, got {num_samples!r}")
        self.controller = controller
        self.in_keys = list(controller.in_keys)
        self.out_keys = ["prior_loc", "prior_scale", "prior_presquash_loc", "prior_presquash_scale"]
        self.num_samples = num_samples
        self.generator = generator
        sigma_d_tensor = _as_positive_tensor("sigma_d", sigma_d, allow_zero=False)
        if sigma_d_tensor.ndim > 1 or sigma_d_tensor.numel() not in (1, controller.action_dim):
            raise ConfigError(
                f"sigma_d: expected a scalar or {controller.action_dim} values, got shape "
                f"{tuple(sigma_d_tensor.shape)}"
            )
        self.register_buffer("sigma_d", sigma_d_tensor)
        noise_keys = list(getattr(controller, "noise_keys", controller.in_keys))
        if isinstance(sigma_model, Mapping):
            unknown = [k for k in sigma_model if k not in noise_keys]
            if unknown:
                raise ConfigError(f"sigma_model: keys {unknown} are not noisy sensors of the controller {noise_keys}")
            per_key = {k: _as_positive_tensor(f"sigma_model[{k}]", v, allow_zero=True) for k, v in sigma_model.items()}
        else:
            value = _as_positive_tensor("sigma_model", sigma_model, allow_zero=True)
            per_key = {k: value for k in noise_keys}
        # Keys whose noise is identically zero are left untouched (and unsampled).
        self._sigma_model = {k: v for k, v in per_key.items() if bool((v > 0).any())}

    def sigma_model(self) -> dict[NestedKey, torch.Tensor]:
        """The non-zero sensor noise levels, by sensor key."""
        return dict(self._sigma_model)

    def sample_noise(
        self, tensordict: TensorDictBase, generator: torch.Generator | None = None
    ) -> dict[NestedKey, torch.Tensor]:
        """Standard-normal draws ``[N, *batch, *sensor]`` for each noisy sensor, in ``in_keys`` order.

        :meth:`moments` scales them by ``sigma_model``; drawing them apart lets
        a caller keep the random draw outside a compiled region.
        """
        noise = {}
        for key in self.in_keys:
            if key in self._sigma_model:
                clean = tensordict.get(key)
                shape = (self.num_samples, *clean.shape)
                noise[key] = torch.randn(shape, generator=generator, dtype=clean.dtype, device=clean.device)
        return noise

    def _tiled_noisy_sensors(
        self, tensordict: TensorDictBase, noise: Mapping[NestedKey, torch.Tensor]
    ) -> TensorDictBase:
        batch = tensordict.batch_size
        tiled = TensorDict(batch_size=[self.num_samples, *batch], device=tensordict.device)
        for key in self.in_keys:
            clean = tensordict.get(key)
            sigma = self._sigma_model.get(key)
            if sigma is None:
                # A read-only broadcast view: controllers must not write to their inputs.
                tiled.set(key, clean.expand(self.num_samples, *clean.shape))
            else:
                tiled.set(key, noise[key] * _cast_like(sigma, clean) + clean)
        return tiled

    def moments(
        self,
        tensordict: TensorDictBase,
        generator: torch.Generator | None = None,
        noise: Mapping[NestedKey, torch.Tensor] | None = None,
    ) -> PriorGaussian:
        """The prior's Gaussian for the sensors in ``tensordict`` (read, not written).

        Args:
            tensordict: holds ``in_keys``, batch shape ``[*batch]``.
            generator: the sensor noise's generator for this call; ``None``
                uses the prior's own ``generator``.
            noise: standard-normal draws from :meth:`sample_noise`, used
                instead of drawing (``generator`` is then unused).

        Returns:
            ``(loc, scale, info)``, ``[*batch, act]`` each and the reduced diagnostics.
        """
        if noise is None:
            noise = self.sample_noise(tensordict, self.generator if generator is None else generator)
        tiled = self._tiled_noisy_sensors(tensordict, noise)
        actions, info = split_controller_output(self.controller(tiled))
        # NaN / inf never reach the moments; info["invalid"] says where they were.
        actions, info = flag_invalid_samples(tensordict, self.in_keys, actions, info)
        # Mean as first sample plus the mean deviation from it: exact when all
        # samples agree (sigma_model = 0) and better conditioned in float32.
        anchor = actions[0]
        loc = (actions - anchor).mean(0).add_(anchor)
        std = (actions - loc).square_().mean(0).sqrt_()  # N^-1 normalisation, as in the paper
        sigma_d = _cast_like(self.sigma_d, std)  # a scalar or per-action floor, broadcast
        scale = torch.maximum(std, sigma_d)
        presquash_loc, presquash_scale = prior_presquash_gaussian(actions, loc, std, sigma_d, self.space)
        reduced = {
            name: value.any(0) if value.dtype == torch.bool else value.float().mean(0) for name, value in info.items()
        }
        return PriorGaussian(loc, scale, reduced, presquash_loc, presquash_scale)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.moments(tensordict).write(tensordict)

    @torch.no_grad()
    def deterministic_action(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The controller's own action on the noiseless sensors (deploy mode ``prior``)."""
        action, _ = split_controller_output(self.controller(tensordict.select(*self.in_keys)))
        return action

    @torch.no_grad()
    def checked_action(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`deterministic_action` with its faults made visible.

        Returns:
            ``(action, invalid)``: ``invalid`` ``[*batch, 1]`` is True where the
            action or the sensors it read were NaN or inf; the action is the
            zero command there (the safe stop), and elsewhere the controller's
            action within the action box [-1, 1] (a controller that overshoots
            saturates, as its actuator would; the fused modes bound the action by tanh).
        """
        action = self.deterministic_action(tensordict)
        invalid = ~torch.isfinite(action).all(-1, keepdim=True)
        invalid |= nonfinite_sensors(tensordict, self.in_keys).unsqueeze(-1)
        return torch.where(invalid, torch.zeros_like(action), action.clamp(-1.0, 1.0)), invalid
