"""Write the 2020 release's trained agent (its policy_160.pkl and reward_func_checkpoint_160) as an ImagineDDPG zip.

    python scripts/import_release.py RELEASE/policy_160.pkl RELEASE/reward_func_checkpoint_160 --final-episodes 10

where RELEASE is a folder holding the release's two files; it writes pretrained/imagine_2020_release.zip.

``sb3_imagine.release`` says what is imported, how the release's word and type orders are mapped, and what the model
holds beyond the release's files (a fresh critic, the 191 train goals as known goals). With ``--final-episodes N``
it also evaluates the agent as ``examples/evaluate.py`` does (N episodes a goal, seeds from 1) and writes the figures
beside the zip (``imagine_2020_release.final.json``: ``sr``, ``sr_per_goal``, ``reward_vs_oracle``, as a run's
``final.json``), which ``scripts/demo_report.py --shipped-model`` reads. The release is MIT-licensed (Flowers Team,
2020): keep its licence notice beside the zip (pretrained/imagine_2020_release.LICENSE).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import tyro

import playground_env  # registers Playground-v1
from sb3_imagine.evaluation import evaluate_agent, goal_sets
from sb3_imagine.goals import GoalRepertoire
from sb3_imagine.release import import_release


@dataclass
class Args:
    policy: tyro.conf.Positional[Path]
    """the release's policy_160.pkl"""
    reward: tyro.conf.Positional[Path]
    """the release's reward_func_checkpoint_160"""
    model_zip: Path = Path("pretrained/imagine_2020_release.zip")
    """the model zip to write"""
    final_episodes: int = 0
    """evaluate the agent, this many episodes a goal, into <model zip stem>.final.json (0: no evaluation)"""
    episodes_trained: int = 96_000
    """the release's training episodes, kept in the figures: epoch 160 of 600 episodes"""
    critic_layer_norm: bool = True
    """give the fresh critic the layer norm (the package's default); --no-critic-layer-norm: the paper's critic"""


def main(args: Args) -> Path:
    env = gym.make("Playground-v1")
    if args.final_episodes < 0:
        raise SystemExit(f"--final-episodes must be 0 or positive, got {args.final_episodes}")
    try:
        model = import_release(
            args.policy, args.reward, env, seed=0, device="cpu", policy_kwargs={"critic_layer_norm": args.critic_layer_norm}
        )
    except (FileNotFoundError, ValueError) as error:
        raise SystemExit(f"error: {error}") from None
    finally:
        env.close()
    args.model_zip.parent.mkdir(parents=True, exist_ok=True)
    model.save(args.model_zip)
    n_known = len(GoalRepertoire.of(model).known_goals)
    print(f"wrote {args.model_zip}: the release's actor and R, a fresh critic, {n_known} known goals")
    if args.final_episodes > 0:
        sets = goal_sets(playground_env.TRAIN_GOALS, playground_env.TEST_GOALS, playground_env.TEST_FAMILIES)
        evaluation = evaluate_agent(
            model,
            lambda: gym.make("Playground-v1"),
            sets,
            n_episodes=args.final_episodes,
            seed=1,
            reward_sets=["train", "test", "test_no_flower"],
            vocabulary=playground_env.VOCABULARY,
        )
        figures = {
            "episodes": args.episodes_trained,
            "final_eval_episodes": args.final_episodes,
            "sr": evaluation.sr,
            "sr_per_goal": evaluation.success_rates,
            "reward_vs_oracle": {name: scores._asdict() for name, scores in evaluation.reward.items()},
        }
        final = args.model_zip.with_name(args.model_zip.stem + ".final.json")
        final.write_text(json.dumps(figures, indent=1) + "\n")
        print(f"wrote {final}: SR train {evaluation.sr['train']:.3f}, test {evaluation.sr['test']:.3f}")
    return args.model_zip


if __name__ == "__main__":
    main(tyro.cli(Args))
