"""A minimal continuous-control TorchRL env for pipeline tests: a 2-D point driven to the origin."""

import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase


class PointEnv(EnvBase):
    """x' = x + 0.1 a, reward -|x|, observation (x, previous action), sensors ("sensors", "pos")."""

    def __init__(self, batch_size=(), horizon=20):
        super().__init__(batch_size=torch.Size(batch_size))
        shape = self.batch_size
        self.horizon = horizon
        self.observation_spec = Composite(
            observation=Unbounded((*shape, 4)), sensors=Composite(pos=Unbounded((*shape, 2)), shape=shape), shape=shape
        )
        self.action_spec = Bounded(-1.0, 1.0, (*shape, 2))
        self.reward_spec = Unbounded((*shape, 1))

    def _reset(self, tensordict=None):
        pos = torch.rand(*self.batch_size, 2, generator=self.rng) * 2 - 1
        self._pos, self._t = pos, torch.zeros(*self.batch_size, 1, dtype=torch.long)
        return self._obs(torch.zeros_like(pos), done=torch.zeros(*self.batch_size, 1, dtype=torch.bool))

    def _obs(self, action, done):
        return TensorDict(
            {
                "observation": torch.cat([self._pos, action], -1),
                "sensors": {"pos": self._pos.clone()},
                "done": done,
                "terminated": torch.zeros_like(done),
                "truncated": done.clone(),
            },
            self.batch_size,
        )

    def _step(self, tensordict):
        action = tensordict["action"]
        self._pos = self._pos + 0.1 * action
        self._t = self._t + 1
        out = self._obs(action, done=self._t >= self.horizon)
        out["reward"] = -self._pos.norm(dim=-1, keepdim=True)
        return out

    def _set_seed(self, seed):
        self.rng = torch.Generator().manual_seed(int(seed))


class GoToOrigin:
    """A proportional controller toward the origin."""

    in_keys = [("sensors", "pos")]
    noise_keys = [("sensors", "pos")]
    action_dim = 2

    def __call__(self, td):
        return (-2.0 * td["sensors", "pos"]).clamp(-1.0, 1.0)
