"""A minimal continuous-control TorchRL env for pipeline tests: a 2-D point driven to the origin."""

import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase


class PointEnv(EnvBase):
    """x' = x + 0.1 a, reward -|x|, observation (x, previous action), sensors ("sensors", "pos")."""

    env_name = "point"

    def __init__(self, batch_size=(), horizon=20, device="cpu"):
        super().__init__(batch_size=torch.Size(batch_size), device=device)
        shape = self.batch_size
        self.horizon = horizon
        self.max_episode_steps = horizon
        self.rng = torch.Generator().manual_seed(0)
        self.observation_spec = Composite(
            observation=Unbounded((*shape, 4)), sensors=Composite(pos=Unbounded((*shape, 2)), shape=shape), shape=shape
        )
        self.action_spec = Bounded(-1.0, 1.0, (*shape, 2))
        self.reward_spec = Unbounded((*shape, 1))
        flag = Categorical(2, (*shape, 1), dtype=torch.bool)
        self.done_spec = Composite(done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=shape)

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

    def episode_metrics(self, rollout):
        """Per episode: the undiscounted return and whether the point ended within 0.1 of the origin."""
        final = rollout["next", "observation"][..., -1, :2].norm(dim=-1)
        return {"return": rollout["next", "reward"].sum((-2, -1)), "success": final < 0.1}

    def summarize(self, metrics):
        return {"success_rate": float(metrics["success"].float().mean()), "return_mean": float(metrics["return"].mean())}


class GoToOrigin:
    """A proportional controller toward the origin (``gain`` 2: near time-optimal; small gains creep)."""

    in_keys = [("sensors", "pos")]
    noise_keys = [("sensors", "pos")]
    action_dim = 2

    def __init__(self, gain: float = 2.0):
        self.gain = gain

    def __call__(self, td):
        return (-self.gain * td["sensors", "pos"]).clamp(-1.0, 1.0)

    @classmethod
    def from_env(cls, env, gain: float = 2.0):
        return cls(gain)
