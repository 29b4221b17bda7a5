"""Navigation controllers: batching, bounds, sign conventions, behaviour in arenas."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
import yaml
from tensordict import TensorDict

from bcf_trl.envs import make_env
from bcf_trl.exceptions import ConfigError
from bcf_trl.priors import ControlPrior, make_controller
from bcf_trl.priors.navigation import APFController, PController, RandomController

BEAMS = 60


def sensors(laser: torch.Tensor, goal: torch.Tensor, prev_action: torch.Tensor | None = None) -> TensorDict:
    batch = laser.shape[:-1]
    prev_action = torch.zeros(*batch, 2) if prev_action is None else prev_action.expand(*batch, 2)
    return TensorDict({"sensors": {"laser": laser, "goal_polar": goal, "prev_action": prev_action}}, batch_size=batch)


def apf() -> APFController:
    return APFController(torch.linspace(-math.pi / 2, math.pi / 2, BEAMS))


def random_sensors(*batch: int, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    laser = torch.rand(*batch, BEAMS, generator=g) * 1.5
    laser[..., ::7] = 0.0  # degenerate readings must not produce NaN
    goal = torch.stack([torch.rand(*batch, generator=g) * 10, (torch.rand(*batch, generator=g) * 2 - 1) * math.pi], -1)
    return sensors(laser, goal, torch.rand(*batch, 2, generator=g) * 2 - 1)


@pytest.mark.parametrize("controller", [apf(), PController()])
def test_batched_over_any_leading_dims_without_cross_talk(controller) -> None:
    td = random_sensors(32, 3)
    batched = controller(td)
    assert batched.shape == (32, 3, 2) and batched.dtype == torch.float32
    assert torch.isfinite(batched).all() and (batched.abs() <= 1).all()
    one_by_one = torch.stack([torch.stack([controller(td[i, j]) for j in range(3)]) for i in range(32)])
    torch.testing.assert_close(batched, one_by_one)


def test_apf_free_space_heads_to_goal() -> None:
    controller = apf()
    laser = torch.full((3, BEAMS), 1.5)
    goal = torch.tensor([[5.0, 0.0], [5.0, 0.8], [5.0, -0.8]])
    action = controller(sensors(laser, goal))
    assert action[0, 0] == pytest.approx(1.0) and action[0, 1] == pytest.approx(0.0, abs=1e-6)
    assert action[1, 1] > 0 and action[2, 1] < 0  # turn toward the goal side


def test_apf_stops_and_turns_when_blocked_ahead() -> None:
    controller = apf()
    angles = torch.linspace(-math.pi / 2, math.pi / 2, BEAMS)
    # A wall 0.4 m ahead of the centre (0.1 m from the robot's front): range = 0.4 / cos(angle).
    laser = (0.4 / angles.cos().clamp_min(1e-3)).clamp(max=1.5)
    action = controller(sensors(laser[None], torch.tensor([[5.0, 0.0]])))[0]
    assert action[0] == 0.0  # no forward motion into the wall
    assert action[1].abs() > 0.5


def test_apf_turn_in_place_keeps_the_previous_turn_direction() -> None:
    """A wall dead ahead, the goal straight behind it: nothing but the previous turn breaks the tie."""
    controller = apf()
    angles = torch.linspace(-math.pi / 2, math.pi / 2, BEAMS)
    laser = (0.4 / angles.cos().clamp_min(1e-3)).clamp(max=1.5).expand(2, BEAMS)
    goal = torch.tensor([[5.0, 0.0], [5.0, 0.0]])
    action = controller(sensors(laser, goal, torch.tensor([[0.0, 1.0], [0.0, -1.0]])))
    assert action[0, 1] > 0.5 and action[1, 1] < -0.5
    # The goal behind the robot: the turn under way goes on instead of flipping at +-pi.
    free = torch.full((2, BEAMS), 1.5)
    behind = torch.tensor([[5.0, math.pi - 0.05], [5.0, math.pi - 0.05]])
    action = controller(sensors(free, behind, torch.tensor([[0.0, -1.0], [0.0, 0.0]])))
    assert action[0, 1] == -1.0 and action[1, 1] == 1.0
    assert (action[:, 0] == 0.0).all()


def test_apf_obstacle_on_the_left_turns_right() -> None:
    controller = apf()
    angles = torch.linspace(-math.pi / 2, math.pi / 2, BEAMS)
    laser = torch.where((angles > 0.3) & (angles < 1.0), torch.tensor(0.55), torch.tensor(1.5))
    action = controller(sensors(laser[None], torch.tensor([[5.0, 0.0]])))[0]
    assert action[1] < 0


def test_p_controller_signs() -> None:
    action = PController()(sensors(torch.zeros(3, 1), torch.tensor([[5.0, 0.0], [5.0, 1.0], [5.0, math.pi - 0.1]])))
    assert action[0].tolist() == [1.0, 0.0]
    assert action[1, 1] > 0 and action[1, 0] < 1
    assert action[2, 0] == 0.0 and action[2, 1] == 1.0  # goal behind: turn on the spot


def test_random_controller_uniform_and_seeded() -> None:
    td = random_sensors(4000)
    a = RandomController(seed=1)(td)
    assert a.shape == (4000, 2) and (a.abs() <= 1).all()
    assert a.mean().abs() < 0.05 and (a.var() - 1 / 3).abs() < 0.02  # U(-1, 1)
    assert torch.equal(a, RandomController(seed=1)(td))


def test_make_controller_and_control_prior() -> None:
    env = make_env("nav")
    env.set_seed(0)
    td = env.reset()
    controller = make_controller("apf", env, repulsive_gain=0.4)
    assert controller.repulsive_gain == 0.4 and len(controller.cos) == env.laser_beams
    prior = ControlPrior(controller, sigma_d=0.5, sigma_model=0.0, num_samples=8)
    out = prior(td.clone())
    torch.testing.assert_close(out["prior_loc"], controller(td))
    assert (out["prior_scale"] == 0.5).all()
    noisy = ControlPrior(controller, sigma_d=1e-3, sigma_model=0.3, num_samples=32)(td.clone())
    assert out["prior_loc"].shape == noisy["prior_loc"].shape == (2,)
    with pytest.raises(ConfigError, match="influence"):
        make_controller("apf", env, influence=-1.0)


def box_arena(tmp_path: Path) -> str:
    path = tmp_path / "box.yaml"
    path.write_text(
        yaml.safe_dump(
            {"name": "box", "size": [12.0, 6.0],
             "obstacles": [{"type": "box", "center": [0.0, 0.0], "half_size": [0.3, 1.0]}],
             "start_region": [[-3.2, -0.2], [-2.8, 0.2]], "goal_region": [[2.8, -0.2], [3.2, 0.2]], "swap": False}
        )
    )
    return str(path)


def run_prior(name: str, arena: str, episodes: int, seed: int = 0) -> dict:
    env = make_env("nav", arena_file=arena, batch_size=[episodes])
    env.set_seed(seed)
    controller = make_controller(name, env)
    with torch.no_grad():
        rollout = env.rollout(env.max_episode_steps, lambda td: td.set("action", controller(td)), break_when_any_done=False)
    return env.episode_metrics(rollout)


def test_p_controller_collides_where_apf_goes_around(tmp_path: Path) -> None:
    arena = box_arena(tmp_path)
    p = run_prior("p", arena, episodes=4)
    assert p["collision"].tolist() == [1.0] * 4
    a = run_prior("apf", arena, episodes=4)
    assert a["success"].tolist() == [1.0] * 4
    assert (a["spl"] < 1.0).all()  # it gets there, on a detour


@pytest.mark.slow
def test_apf_solves_the_training_arenas() -> None:
    metrics = run_prior("apf", None, episodes=50)
    assert metrics["collision"].mean() == 0.0
    assert metrics["success"].mean() >= 0.9
    assert metrics["spl"].mean() < 0.95  # reactive: it gets there on detours, the gap a learner can close
