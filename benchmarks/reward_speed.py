"""Speed of the learned reward function: relabelling predictions, training batches and epochs.

Random states of the Playground's shape (240 values, 3 objects) and random goal ids; the numbers
do not depend on the data. Run: ``python benchmarks/reward_speed.py`` (``--help`` for the sizes).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Callable

import numpy as np
import torch as th

from playground_env.objects import EPISODE_CONSTANT_FEATURES, EPISODE_LENGTH
from sb3_imagine.buffers import ImagineReplayBuffer
from sb3_imagine.defaults import defaults_of
from sb3_imagine.reward.memory import MEMORY_CAPACITY, RewardMemory
from sb3_imagine.reward.network import RewardNetwork
from sb3_imagine.reward.trainer import RewardFitConfig, RewardTrainer

STATE_DIM = 240
VOCAB_SIZE = 51
MAX_LENGTH = 4


def best_time(function: Callable[[], object], n_repeats: int) -> float:
    """Smallest wall time of ``n_repeats`` calls, after one warm-up call, in seconds."""
    function()
    times = []
    for _ in range(n_repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--torch-threads", type=int, default=2, help="torch threads")
    parser.add_argument("--n-states", type=int, default=256, help="states per relabelling call")
    n_candidate_goals = defaults_of(ImagineReplayBuffer)["n_candidate_goals"]
    parser.add_argument("--n-goals", type=int, default=n_candidate_goals, help="candidate goals per relabelling call")
    parser.add_argument(
        "--rescore-episodes", type=int, default=40, help="whole episodes per rescoring call (the buffer's chunk)"
    )
    parser.add_argument("--n-known-goals", type=int, default=191, help="goals in the reward memory")
    parser.add_argument("--memory-size", type=int, default=MEMORY_CAPACITY, help="labelled final states in the reward memory")
    parser.add_argument("--n-repeats", type=int, default=20, help="timed repeats (the fastest is reported)")
    args = parser.parse_args()
    th.set_num_threads(args.torch_threads)
    rng = np.random.default_rng(0)
    th.manual_seed(0)

    network = RewardNetwork(VOCAB_SIZE)
    states = th.as_tensor(rng.normal(size=(args.n_states, STATE_DIM)), dtype=th.float32)
    goal_ids = th.as_tensor(rng.integers(1, VOCAB_SIZE, size=(args.n_goals, MAX_LENGTH)))
    with th.no_grad():
        embeddings = network.embed(goal_ids)
        pairwise = best_time(lambda: network.pairwise(states, embeddings), args.n_repeats)
        # Every goal in one block of the matrix product: the pass before it took goals in chunks.
        one_block = best_time(lambda: network.pairwise(states, embeddings, goal_chunk_size=args.n_goals), args.n_repeats)
    n_pairs = args.n_states * args.n_goals
    print(f"torch threads: {th.get_num_threads()}, CPU capability: {th.backends.cpu.get_cpu_capability()}")
    print(
        f"pairwise {args.n_states} states x {args.n_goals} goals ({n_pairs} pairs): {pairwise * 1e3:.2f} ms "
        f"({n_pairs / pairwise / 1e6:.2f} M pairs/s; every goal in one block: {one_block * 1e3:.2f} ms, "
        f"{n_pairs / one_block / 1e6:.2f} M pairs/s)"
    )

    # The replay memory's rescoring: whole episodes whose episode-constant features (Playground-v1's object types and
    # colours, and their changes) keep one value, as the buffer stores them, scored by pairwise and by episode.
    n_rows = EPISODE_LENGTH + 1
    episodes = th.as_tensor(rng.normal(size=(args.rescore_episodes, n_rows, STATE_DIM)), dtype=th.float32)
    constant = list(EPISODE_CONSTANT_FEATURES)
    episodes[:, :, constant] = episodes[:, :1, constant]
    episodes[:, :, [index for index in constant if index >= STATE_DIM // 2]] = 0.0
    flat_states = episodes.reshape(-1, STATE_DIM)
    with th.no_grad():
        flat = best_time(lambda: network.pairwise(flat_states, embeddings), args.n_repeats // 4 + 1)
        by_episode = best_time(lambda: network.pairwise_episodes(episodes, embeddings), args.n_repeats // 4 + 1)
    n_pairs = len(flat_states) * args.n_goals
    print(
        f"rescoring {args.rescore_episodes} episodes of {n_rows} states x {args.n_goals} goals ({n_pairs} pairs): pairwise "
        f"{flat * 1e3:.1f} ms ({n_pairs / flat / 1e6:.2f} M pairs/s), by episode {by_episode * 1e3:.1f} ms "
        f"({n_pairs / by_episode / 1e6:.2f} M pairs/s, {flat / by_episode:.2f}x)"
    )

    # A full memory whose goals each hold in about 10% of the states, labelled exhaustively.
    goals = [f"goal {i}" for i in range(args.n_known_goals)]
    goal_words = {goal: rng.integers(1, VOCAB_SIZE, size=MAX_LENGTH) for goal in goals}
    memory = RewardMemory(capacity=args.memory_size)
    holds = rng.random((args.memory_size, args.n_known_goals)) < 0.1
    for state, row in zip(rng.normal(size=(args.memory_size, STATE_DIM)), holds, strict=True):
        memory.add(state, [goals[j] for j in np.flatnonzero(row)])

    def encode(sentences: list[str]) -> np.ndarray:
        return np.stack([goal_words[sentence] for sentence in sentences])

    epoch_batches = 200
    fit = dataclasses.replace(RewardFitConfig.release(), n_batches_per_epoch=epoch_batches, max_epochs=1)
    trainer = RewardTrainer(network, memory, encode, fit)
    start = time.perf_counter()
    metrics = trainer.fit()
    epoch = time.perf_counter() - start
    print(
        f"fit of one epoch ({epoch_batches} batches of 512, {args.n_known_goals} goals, memory {len(memory)}): {epoch:.2f} s"
    )
    print(
        f"  per training batch (setup and held-out evaluation spread over the batches): {epoch / epoch_batches * 1e3:.2f} ms"
    )
    print(f"  held-out F1 on random labels (meaningless, a smoke check): {metrics.f1:.3f}")


if __name__ == "__main__":
    main()
