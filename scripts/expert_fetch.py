"""Is the fetch of a grow goal hard to find, or hard to learn? Put it in the replay memory and see.

    python scripts/expert_fetch.py --expert-fetch-share 0.5 --reward-source oracle --goal-family grow \\
        --imagination none --total-episodes 2400 --output-dir runs/expert_fetch

Trains as ``examples/train_imagine.py`` with the same flags (all of them, resume included; ``args.json`` keeps the
share), except that in a share of
the grow episodes that start empty-handed the scripted expert (``playground_env.expert``) acts until a supply is in
hand: it walks onto the supply and grasps it, without exploration noise; the policy acts from then on, as usual. The
evaluations start every episode empty-handed, as always, so their grow success rate says whether the policy learned
the fetch it was shown. A diagnostic, not an agent: an IMAGINE agent has no expert (docs/defaults.md, "Two-step
skills: grow goals").
"""

from __future__ import annotations

import importlib.util
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from playground_env.expert import expert_action
from playground_env.grammar import decode_goal, holds_one, sentence_index
from sb3_imagine import ImagineDDPG, run_settings
from sb3_imagine.run_folder import fields_on_command_line, flat_settings

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SUPPLY_IN_HAND = int(sentence_index(["grasp any supply"])[0])


def holds_a_supply(state: np.ndarray) -> bool:
    """Whether the agent holds a supply in a 240-value state (the grammar's ``grasp any supply``)."""
    return holds_one(state, SUPPLY_IN_HAND)


class ExpertFetchDDPG(ImagineDDPG):
    """:class:`ImagineDDPG` whose grow episodes start, with probability ``expert_fetch_share``, with the expert's fetch.

    Which episodes do is drawn at each episode's first action from a generator of the model's seed, so a run
    repeats itself; the expert's actions are stored in the replay memory as the policy's would be.
    """

    expert_fetch_share = 0.0

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):  # type: ignore[no-untyped-def]
        action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)
        if not hasattr(self, "_fetch_rng"):
            self._fetch_rng = np.random.default_rng(self.seed)
            self._expert_fetches = np.zeros(n_envs, dtype=bool)
            self._episode_starts = np.ones(n_envs, dtype=bool)
        assert self._last_obs is not None
        states, goal_ids = self._last_obs["observation"], self._last_obs["desired_goal"]  # type: ignore[index]
        for i in range(n_envs):
            goal, held = decode_goal(goal_ids[i]), holds_a_supply(states[i])
            if self._episode_starts[i]:
                fetch = goal.startswith("grow ") and not held
                self._expert_fetches[i] = fetch and self._fetch_rng.random() < self.expert_fetch_share
            elif held:
                self._expert_fetches[i] = False  # the fetch is done: the policy carries
            if self._expert_fetches[i]:
                buffer_action[i] = expert_action(states[i], goal)
                action[i] = self.policy.unscale_action(buffer_action[i : i + 1])[0]
        return action, buffer_action

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos):  # type: ignore[no-untyped-def]
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        self._episode_starts = np.asarray(dones, dtype=bool).copy()


@dataclass
class Args(run_settings.Args):
    """examples/train_imagine.py's flags, and the share of the grow episodes whose fetch the expert does"""

    expert_fetch_share: float = 0.5
    """probability that a grow episode starting empty-handed has the expert fetch its supply"""


def load_train_imagine():  # type: ignore[no-untyped-def]
    """``examples/train_imagine.py`` as a module (the examples are files, not a package)."""
    spec = importlib.util.spec_from_file_location("train_imagine", EXAMPLES / "train_imagine.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main(args: Args, given: list[str] | None = None) -> dict:
    if not 0.0 <= args.expert_fetch_share <= 1.0:
        raise SystemExit(f"--expert-fetch-share must be a probability, got {args.expert_fetch_share}")
    train_imagine = load_train_imagine()
    train = train_imagine.run

    def run(settings: Args) -> dict:  # the settings of the run, a resumed one's from its args.json
        ExpertFetchDDPG.expert_fetch_share = settings.expert_fetch_share
        return train(settings)

    train_imagine.ImagineDDPG = ExpertFetchDDPG  # the class train_imagine.py builds and resumes
    train_imagine.run = run
    return train_imagine.main(args, given=given)


if __name__ == "__main__":
    main(tyro.cli(Args), given=fields_on_command_line(sys.argv[1:], list(flat_settings(Args()))))
