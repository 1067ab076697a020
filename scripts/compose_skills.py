"""Can an agent compose two skills it has? Its success rates acting on each goal directly, and through a subgoal.

    python scripts/compose_skills.py                                          # the shipped agent
    python scripts/compose_skills.py --model runs/demo/model.zip --episodes 10 --subgoal "grasp any water"

Plays the final evaluation of ``examples/train_imagine.py`` (every train and test goal on its social-partner scenes,
reset seeds from ``--seed`` on, success by the env's oracle) three ways, with no training in between:

- **as trained**: the model as saved (through the stepping stones it acts through, if it learned some with
  ``train_imagine.py --stepping-stones``);
- **goals only**: acting on every goal directly (the paper's agent);
- **given subgoal**: every grow goal acted on through ``--subgoal`` until the agent's reward function says it holds
  (``sb3_imagine.subgoals``), the other goals directly;
- with ``--stone-episodes N``, **through stones learned by trial**: stepping stones learned on the agent as it is.

The third is a probe, not a learned behaviour: it tells how far the agent's grasp and carry skills would go if it
chained them, the ceiling of what the stones can learn. With ``--replay CHECKPOINT/replay_buffer.pkl`` (a checkpoint
of the same run) it also prints, for the ``--explain`` goals, what the agent's own episodes reached on the way before
their events, as the model's R judges them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
import tyro
from stable_baselines3.common.env_util import make_vec_env

import playground_env
from playground_env import PlaygroundEnv
from playground_env.objects import EPISODE_LENGTH
from sb3_imagine import ImagineDDPG, ImagineReplayBuffer, LearnedRewardCallback
from sb3_imagine.checkpoint import read_checkpoint_state
from sb3_imagine.evaluation import evaluate_agent, goal_sets
from sb3_imagine.goal_choice import SteppingStoneChooser
from sb3_imagine.goals import GoalRepertoire
from sb3_imagine.language import Vocabulary
from sb3_imagine.stepping_stones import SteppingStones
from sb3_imagine.subgoals import SubgoalMap, replay_counts

PRETRAINED = Path(__file__).resolve().parent.parent / "pretrained" / "imagine.zip"


@dataclass
class Args:
    model: Path = PRETRAINED
    """the agent (a model.zip written by examples/train_imagine.py)"""
    subgoal: str = "grasp any supply"
    """the sentence every grow goal is acted on through in the third evaluation"""
    episodes: int = 10
    """episodes per goal"""
    seed: int = 1
    """reset seed of the first episode (1: the final evaluation's)"""
    replay: Path | None = None
    """a checkpoint's replay_buffer.pkl of the same run: print what its episodes reached before the --explain goals"""
    explain: tuple[str, ...] = ("grow any animal",)
    """with --replay, the goals whose events and most frequent preconditions to print; with stones, whose arms"""
    checkpoint: Path | None = None
    """a checkpoint folder of a run trained with --stepping-stones: print its learned stones (the goal -> stone table
    and, for the --explain goals, every arm's estimated success and trials), which the run's goal chooser keeps"""
    stone_episodes: int = 0
    """if positive, also learn stepping stones by trial on the agent as it is (no updates): this many exploring
    episodes on its known and imagined goals, the first third on the goals alone (the stones' candidates are read
    from them), then with stones drawn by Thompson sampling and judged by the agent's R"""
    torch_threads: int = 1
    """torch threads"""


def success_by_family(success_rates: dict[str, float]) -> dict[str, float]:
    """Mean success rate per (set, predicate), e.g. ``train grow``; test goals are those of ``playground_env.TEST_GOALS``."""
    families: dict[str, list[float]] = {}
    test = set(playground_env.TEST_GOALS)
    for goal, rate in success_rates.items():
        families.setdefault(f"{'test' if goal in test else 'train'} {goal.split()[0]}", []).append(rate)
    return {family: float(np.mean(rates)) for family, rates in sorted(families.items())}


def load_replay(model: ImagineDDPG, replay: Path) -> ImagineReplayBuffer:
    """A saved replay buffer in place of the model's, scored by the model's R (or the env's oracle, for a buffer of
    ``reward_source="oracle"``)."""
    if model.get_env() is None:
        model.set_env(make_vec_env(PlaygroundEnv, n_envs=model.n_envs))
    model.load_replay_buffer(replay)
    buffer = model.replay_buffer
    assert isinstance(buffer, ImagineReplayBuffer), f"{replay} holds no ImagineReplayBuffer"
    buffer.attach_reward_network(model.policy.reward_network)
    return buffer


def preconditions(buffer: ImagineReplayBuffer, goals: tuple[str, ...], top: int = 4) -> dict[str, tuple[int, dict]]:
    """For each of ``goals`` among the buffer's candidates: its events (counted as the stepping stones count them) and
    the known goals most often reached on the way, with the share of the events each held before."""
    candidates, counts = replay_counts(buffer, Vocabulary(playground_env.VOCABULARY).decode)
    result = {}
    for goal in goals:
        if counts is None or goal not in candidates:
            continue
        g = candidates.index(goal)
        share = counts.before[g, : buffer.n_known] / max(int(counts.events[g]), 1)
        if g < buffer.n_known:
            share[g] = -1.0  # not its own precondition
        best = np.argsort(-share)[:top]
        result[goal] = (int(counts.events[g]), {candidates[h]: float(share[h]) for h in best if share[h] > 0})
    return result


def stones_by_trial(model: ImagineDDPG, n_episodes: int, seed: int, n_envs: int = 6) -> tuple[ImagineDDPG, SteppingStones]:
    """A copy of ``model``'s networks that learned stepping stones by trial, exploring as in training with no updates,
    and the stones: the first third of ``n_episodes`` on its goals alone, then through stones (``policy.subgoals`` is
    the table it acts through)."""
    repertoire = GoalRepertoire.of(model)
    if not repertoire.known_goals:
        raise SystemExit("the model keeps no known goals (imagine_state): stones are chosen among them")
    env = make_vec_env("playground_env:Playground-v1", n_envs=n_envs, seed=seed)
    trial = ImagineDDPG(
        "ImaginePolicy",
        env,
        buffer_size=(n_episodes + n_envs) * EPISODE_LENGTH,
        gradient_steps=0,
        policy_kwargs={key: getattr(model.policy, key) for key in ("architecture", "critic_layer_norm")},
        seed=seed,
        device="cpu",
    )
    trial.policy.load_state_dict(model.policy.state_dict())  # loading bumps R's version: its verdicts count
    setattr(trial, GoalRepertoire.ATTRIBUTE, repertoire.to_dict())
    chooser = SteppingStoneChooser(seed=seed)
    # The model's goals, none added and no reward fit: the stones are learned on the agent as it is.
    loop = LearnedRewardCallback(
        imagination=None, first_reward_update=10**9, goal_chooser=chooser, allowed_goals=repertoire.known_goals
    )
    first = n_episodes // 3
    trial.learn(first * EPISODE_LENGTH, callback=loop)
    chooser.reward_fitted()  # the candidates, from the episodes so far
    trial.learn((n_episodes - first) * EPISODE_LENGTH, callback=loop, reset_num_timesteps=False)
    env.close()
    return trial, chooser.stones


def checkpoint_stones(checkpoint: Path) -> SteppingStones:
    """The stepping stones a run's goal chooser had learned at ``checkpoint`` (its ``state.pkl``)."""
    state = read_checkpoint_state(checkpoint)
    callbacks = dict(state["callbacks"])
    chooser = callbacks.get("LearnedRewardCallback", {}).get("goal_chooser", {})
    if "stones" not in chooser:
        raise SystemExit(f"{checkpoint} holds no stepping stones: its run was not trained with --stepping-stones")
    return SteppingStones.from_state_dict(chooser["stones"])


def print_stones(stones: SteppingStones, goals: tuple[str, ...]) -> None:
    """The goal -> stone table a model acts through, and for ``goals`` every arm's estimated success and trials."""
    table = stones.table()
    print(f"{len(table)} goals act through a stone: {sorted({stone for stone, _, _ in table.values()})}")
    for goal in goals:
        arms = stones.arms(goal)
        listed = ", ".join(f"{stone or 'no stone'} {mean:.2f} ({trials:.1f} trials)" for stone, (mean, trials) in arms.items())
        print(f"  {goal}: {'through ' + repr(table[goal][0]) if goal in table else 'no stone'}; {listed or 'never tried'}")


def compose(
    model: ImagineDDPG,
    subgoal: str,
    n_episodes: int,
    seed: int,
    by_trial: SubgoalMap | None = None,
) -> dict[str, dict[str, float]]:
    """Success rates per goal set and per (set, predicate): as trained, goals only, through ``subgoal`` and, when
    given, through the stones learned ``by_trial``."""
    vocabulary = Vocabulary(playground_env.VOCABULARY)
    vocabulary.encode(subgoal)  # an unknown word raises, naming it
    sets = goal_sets(playground_env.TRAIN_GOALS, playground_env.TEST_GOALS, playground_env.TEST_FAMILIES)
    grow = [goal for goal in [*playground_env.TRAIN_GOALS, *playground_env.TEST_GOALS] if goal.split()[0] == "grow"]
    own = model.policy.subgoals
    ways = {
        "as trained": own,
        "goals only": None,
        f"grow through '{subgoal}'": SubgoalMap.from_sentences(dict.fromkeys(grow, subgoal), vocabulary.encode_batch),
    }
    if by_trial is not None:
        ways["through stones learned by trial"] = by_trial
    results = {}
    try:
        for name, subgoals in ways.items():
            model.set_subgoals(subgoals)
            evaluation = evaluate_agent(model, lambda: gym.make("Playground-v1"), sets, n_episodes=n_episodes, seed=seed)
            results[name] = {**{f"SR {key}": value for key, value in evaluation.sr.items()}}
            results[name].update(success_by_family(evaluation.success_rates))
    finally:
        model.set_subgoals(own)
    return results


def table(results: dict[str, dict[str, float]]) -> str:
    columns = ["SR train", "SR test", "train go", "train grasp", "train grow", "test grasp", "test grow"]
    lines = ["| acting | " + " | ".join(columns) + " |", "| --- |" + " --- |" * len(columns)]
    for name, row in results.items():
        lines.append(f"| {name} | " + " | ".join(f"{row.get(column, float('nan')):.2f}" for column in columns) + " |")
    return "\n".join(lines)


def main(args: Args) -> None:
    th.set_num_threads(args.torch_threads)
    model = ImagineDDPG.load(args.model, device="cpu")
    if args.replay is not None:
        for goal, (events, shares) in preconditions(load_replay(model, args.replay), args.explain).items():
            listed = ", ".join(f"{first} {share:.2f}" for first, share in shares.items())
            print(f"{goal}: {events} events; reached on the way before them: {listed}")
    if args.checkpoint is not None:
        print_stones(checkpoint_stones(args.checkpoint), args.explain)
    by_trial = None
    if args.stone_episodes > 0:
        trial, stones = stones_by_trial(model, args.stone_episodes, args.seed)
        print_stones(stones, args.explain)
        by_trial = trial.policy.subgoals
    print(table(compose(model, args.subgoal, args.episodes, args.seed, by_trial)))


if __name__ == "__main__":
    main(tyro.cli(Args))
