"""scripts/expert_fetch.py: the expert fetches the supply in the chosen grow episodes, the policy acts otherwise."""

import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from playground_env import PlaygroundEnv
from playground_env.expert import expert_action
from playground_env.grammar import decode_goal


@pytest.fixture(scope="module")
def expert_fetch(import_script):
    return import_script("expert_fetch")


class ActionsAgainstTheExpert(BaseCallback):
    """Per episode, its steps before the first one that starts with a supply in hand (the fetch) and those after:
    whether each action equalled the expert's."""

    def __init__(self, holds_a_supply):
        super().__init__()
        self.holds_a_supply, self.fetches, self.carries, self.current = holds_a_supply, [], [], {}

    def _on_step(self) -> bool:
        obs, actions, dones = self.model._last_obs, self.locals["buffer_actions"], self.locals["dones"]
        for i, (state, goal_ids, action) in enumerate(zip(obs["observation"], obs["desired_goal"], actions, strict=True)):
            fetch, carry = self.current.setdefault(i, ([], []))
            matches = np.allclose(action, expert_action(state, decode_goal(goal_ids)), atol=1e-6)
            (carry if carry or self.holds_a_supply(state) else fetch).append(matches)
            if dones[i]:
                self.fetches.append(self.current.pop(i)[0])
                self.carries.append(carry)
        return True


@pytest.mark.parametrize("share", [0.0, 1.0])
def test_the_expert_fetches_in_the_chosen_grow_episodes_and_the_policy_carries(expert_fetch, share):
    env = make_vec_env(PlaygroundEnv, n_envs=2, seed=0)
    env.env_method("set_goal_pool", ["grow any animal"])
    expert_fetch.ExpertFetchDDPG.expert_fetch_share = share
    model = expert_fetch.ExpertFetchDDPG(
        "ImaginePolicy", env, seed=0, batch_size=32, gradient_steps=1, replay_buffer_kwargs={"reward_source": "oracle"}
    )
    record = ActionsAgainstTheExpert(expert_fetch.holds_a_supply)
    model.learn(4 * 50, callback=record)
    assert len(record.fetches) == 4  # 200 steps of 2 envs
    fetching = [m for steps in record.fetches for m in steps]
    carrying = [m for steps in record.carries for m in steps]
    if share:
        # Every step up to the grasp is the expert's, and the expert does grasp the supply in every episode; then the
        # policy acts (with its exploration), not the expert.
        assert all(fetching) and all(record.carries) and not any(carrying)
    else:
        assert fetching and not any(fetching)


def test_the_share_must_be_a_probability(expert_fetch):
    with pytest.raises(SystemExit, match="probability"):
        expert_fetch.main(expert_fetch.Args(expert_fetch_share=1.5))
