"""The 2020 release's trained agent as an ImagineDDPG model: its actor and its learned reward R.

The reference implementation of IMAGINE (Colas, Karch, Lair et al., 2020; MIT licence, Flowers Team) ships, for the
run whose numbers the paper reports, the policy of epoch 160 (``policy_160.pkl``: ``[o_mean, o_std, g_mean, g_std,
actor state dict]``, no critic) and the reward function of the same epoch (``reward_func_checkpoint_160``: the
LSTM, the cast, the per-object MLP and the neural OR). Their layers are :class:`~sb3_imagine.policies.ImaginePolicy`'s
one for one (docs/architecture.md); two orders differ and are mapped by name:

- the words: the release numbers them ``pad`` first, then in alphabetical order; the env's ``vocabulary`` gives
  each of its ids a word, and the LSTM's input columns are reordered to it;
- the object types: the release's one-hot is in alphabetical order of the type names, the env's in its catalogue's
  order (``env.object_types``); the type features of every object slot (and of their change since reset) are
  reordered in the first layers that read a slot and in the gates (casts) that scale them.

What the model holds beyond the release's files, and why:

- a fresh critic (and its target), as the release ships none: a learner that continues from this model must fit it
  before the actor follows it (``ImagineDDPG(critic_warmup_steps=...)``);
- the known goals: the 191 train goals (``env.train_goals``), every sentence the release's social partner could say,
  which its agent had heard by epoch 160 (the paper, Figure 3a: all train goals are discovered early); no imagined
  goals, as the release does not save them; an episode count of 0, so that a continued run's schedules start afresh.

``model.release_import`` (:data:`RELEASE_ATTRIBUTE`) records the source files and these choices, and is saved with the model.

    python scripts/import_release.py POLICY_PKL REWARD_CHECKPOINT --model-zip pretrained/imagine_2020_release.zip
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch as th
from stable_baselines3.common.type_aliases import GymEnv

from sb3_imagine.ddpg import ImagineDDPG
from sb3_imagine.goals import GoalRepertoire
from sb3_imagine.policies import ImaginePolicy

#: The model attribute that records an import (saved with the model).
RELEASE_ATTRIBUTE = "release_import"
# The release's tensors for the Playground (100 LSTM units, slots of 84 features, 51 word ids, 3 objects): each name,
# its shape, where it goes in ImaginePolicy, and which of its axes reads an object slot (types reordered) or the words
# (ids reordered); None: copied as it is.
TensorLayout = dict[str, tuple[tuple[int, ...], str, str | None]]
ACTOR_LAYOUT: TensorLayout = {
    "fc_cast.fc_layers.0.weight": ((84, 100), "net.gate.linear.weight", "slot_rows"),
    "fc_cast.fc_layers.0.bias": ((84,), "net.gate.linear.bias", "slot_rows"),
    "fc_actor.fc_layers.0.weight": ((256, 84), "net.encoder.0.weight", "slot_columns"),
    "fc_actor.fc_layers.0.bias": ((256,), "net.encoder.0.bias", None),
    "fc_actor.fc_layers.1.weight": ((252, 256), "net.encoder.2.weight", None),
    "fc_actor.fc_layers.1.bias": ((252,), "net.encoder.2.bias", None),
    "fc_pi.fc_layers.0.weight": ((256, 252), "net.head.0.weight", None),
    "fc_pi.fc_layers.0.bias": ((256,), "net.head.0.bias", None),
    "fc_pi.fc_layers.1.weight": ((3, 256), "net.head.2.weight", None),
    "fc_pi.fc_layers.1.bias": ((3,), "net.head.2.bias", None),
}
REWARD_LAYOUT: TensorLayout = {
    "lstm.weight_ih_l0": ((400, 51), "encoder.lstm.weight_ih_l0", "word_columns"),
    "lstm.weight_hh_l0": ((400, 100), "encoder.lstm.weight_hh_l0", None),
    "lstm.bias_ih_l0": ((400,), "encoder.lstm.bias_ih_l0", None),
    "lstm.bias_hh_l0": ((400,), "encoder.lstm.bias_hh_l0", None),
    "fc_cast.fc_layers.0.weight": ((84, 100), "cast.linear.weight", "slot_rows"),
    "fc_cast.fc_layers.0.bias": ((84,), "cast.linear.bias", "slot_rows"),
    "fc_reward.fc_layers.0.weight": ((100, 84), "object_mlp.0.weight", "slot_columns"),
    "fc_reward.fc_layers.0.bias": ((100,), "object_mlp.0.bias", None),
    "fc_reward.fc_layers.1.weight": ((1, 100), "object_mlp.2.weight", None),
    "fc_reward.fc_layers.1.bias": ((1,), "object_mlp.2.bias", None),
    # The OR (Linear 3 -> 16, tanh, 16 -> 16, tanh, 16 -> 1, sigmoid) is NeuralOR's.
    "or_model.fc1.weight": ((16, 3), "or_net.net.0.weight", None),
    "or_model.fc1.bias": ((16,), "or_net.net.0.bias", None),
    "or_model.fc2.weight": ((16, 16), "or_net.net.2.weight", None),
    "or_model.fc2.bias": ((16,), "or_net.net.2.bias", None),
    "or_model.fc3.weight": ((1, 16), "or_net.net.4.weight", None),
    "or_model.fc3.bias": ((1,), "or_net.net.4.bias", None),
}
ACTOR_SHAPES = {name: shape for name, (shape, _, _) in ACTOR_LAYOUT.items()}
REWARD_SHAPES = {name: shape for name, (shape, _, _) in REWARD_LAYOUT.items()}


class ReleaseWeights(NamedTuple):
    """The release's two files, read and checked: the actor's and the reward function's tensors, by their names."""

    actor: dict[str, th.Tensor]
    reward: dict[str, th.Tensor]


def _legacy_load(path: Path, what: str) -> Any:
    if not path.is_file():
        raise FileNotFoundError(f"no {what} at {str(path)!r}")
    # The release saved these with torch.save of plain Python containers holding numpy arrays (the normalisers), which
    # torch's weights_only loader refuses; they are unpickled in full, so load only files you trust.
    return th.load(path, map_location="cpu", weights_only=False)


def _checked(state: object, shapes: Mapping[str, tuple[int, ...]], path: Path, what: str) -> dict[str, th.Tensor]:
    if not isinstance(state, Mapping):
        raise ValueError(f"{path} is not the release's {what}: expected a state dict, found a {type(state).__name__}")
    missing, unexpected = sorted(shapes.keys() - state.keys()), sorted(state.keys() - shapes.keys())
    if missing or unexpected:
        raise ValueError(
            f"{path} is not the release's {what}: missing tensors {missing or 'none'}, unexpected tensors "
            f"{unexpected or 'none'}"
        )
    wrong = {
        name: tuple(th.as_tensor(state[name]).shape)
        for name in shapes
        if tuple(th.as_tensor(state[name]).shape) != shapes[name]
    }
    if wrong:
        details = ", ".join(f"{name} is {shape}, expected {shapes[name]}" for name, shape in wrong.items())
        raise ValueError(f"{path} is not the release's {what} for the Playground: {details}")
    return {name: th.as_tensor(state[name]).detach().float().clone() for name in shapes}


def read_release(policy_path: str | Path, reward_path: str | Path) -> ReleaseWeights:
    """Read and check the release's ``policy_160.pkl`` and ``reward_func_checkpoint_160``.

    :param policy_path: the policy file: ``[o_mean (240), o_std (240), g_mean (100), g_std (100), actor state dict]``
    :param reward_path: the reward function's state dict
    :return: both sets of tensors, as float32 on the CPU
    :raises ValueError: a file of another layout (other keys or shapes), or normalisers that are not the identity
    """
    policy_path, reward_path = Path(policy_path), Path(reward_path)
    policy = _legacy_load(policy_path, "release policy file")
    if not isinstance(policy, Sequence) or isinstance(policy, (str, bytes)) or len(policy) != 5:
        raise ValueError(
            f"{policy_path} is not the release's policy file: expected a list [o_mean, o_std, g_mean, g_std, actor "
            f"state dict], found {type(policy).__name__}"
            + (f" of length {len(policy)}" if isinstance(policy, Sequence) else "")
        )
    for name, value, size, identity in zip(
        ("o_mean", "o_std", "g_mean", "g_std"), policy[:4], (240, 240, 100, 100), (0, 1, 0, 1), strict=True
    ):
        array = np.asarray(value, dtype=np.float64)
        if array.shape != (size,):
            raise ValueError(
                f"{policy_path} is not the release's policy file: {name} has shape {array.shape}, expected ({size},)"
            )
        # The agent reads raw states and goal embeddings (the run's normalize_obs was false): other normalisers would
        # need a layer that ImaginePolicy does not have.
        if not np.all(array == identity):
            raise ValueError(
                f"{policy_path}: {name} is not all {identity}; only a policy trained without normalisation imports"
            )
    actor = _checked(policy[4], ACTOR_SHAPES, policy_path, "actor state dict")
    reward = _checked(_legacy_load(reward_path, "release reward checkpoint"), REWARD_SHAPES, reward_path, "reward checkpoint")
    return ReleaseWeights(actor, reward)


def word_order(vocabulary: Sequence[str]) -> np.ndarray:
    """For each id of ``vocabulary`` (padding first), the release's id of the same word: (vocab_size,) ints.

    The release numbers ``pad`` 0 and then its words in alphabetical order.
    """
    words = list(vocabulary[1:])
    if len(set(words)) != len(words):
        raise ValueError("the vocabulary repeats a word")
    release_ids = {word: index + 1 for index, word in enumerate(sorted(words))}
    return np.array([0] + [release_ids[word] for word in words])


def slot_order(object_types: Sequence[str], body_features: int, object_features: int) -> np.ndarray:
    """For each feature of an object slot [body, Δbody, object, Δobject], the release's index of the same feature.

    The type one-hot opens each object block; the release's is in alphabetical order of the type names.

    :return: (2 * (body_features + object_features),) ints
    """
    types = list(object_types)
    if len(set(types)) != len(types) or len(types) > object_features:
        raise ValueError(f"object_types must be distinct names, at most {object_features} of them, got {types}")
    release_position = {name: index for index, name in enumerate(sorted(types))}
    per_object = np.arange(object_features)
    per_object[: len(types)] = [release_position[name] for name in types]
    body = np.arange(2 * body_features)
    start = 2 * body_features
    return np.concatenate([body, start + per_object, start + object_features + per_object])


def _mapped(tensor: th.Tensor, axis: str | None, slots: np.ndarray, words: np.ndarray) -> th.Tensor:
    # Our feature (or word) j is the release's slots[j] (words[j]): take that row or column.
    if axis == "slot_rows":
        return tensor[th.as_tensor(slots)]
    if axis == "slot_columns":
        return tensor[:, th.as_tensor(slots)]
    if axis == "word_columns":
        return tensor[:, th.as_tensor(words)]
    return tensor


def _load(
    module: th.nn.Module, tensors: Mapping[str, th.Tensor], layout: TensorLayout, slots: np.ndarray, words: np.ndarray
) -> None:
    state = module.state_dict()
    for name, (_, target, axis) in layout.items():
        value = _mapped(tensors[name], axis, slots, words)
        if state[target].shape != value.shape:
            raise ValueError(
                f"the model's {target} has shape {tuple(state[target].shape)}, the release's {name} {tuple(value.shape)}"
            )
        state[target] = value
    module.load_state_dict(state)


def import_release(policy_path: str | Path, reward_path: str | Path, env: GymEnv, **model_kwargs: Any) -> ImagineDDPG:
    """An ImagineDDPG model with the release's actor (and target actor), its R with its language encoder and OR, a
    fresh critic, and the 191 train goals as its known goals (the module's docstring says why).

    :param policy_path: the release's ``policy_160.pkl``
    :param reward_path: the release's ``reward_func_checkpoint_160``
    :param env: a Playground env (one env or a VecEnv): its ``vocabulary``, ``object_types``, ``state_layout`` and
        ``train_goals`` map the release's orders and give the known goals
    :param model_kwargs: forwarded to :class:`ImagineDDPG` (e.g. ``seed``, ``device``, ``buffer_size``); the policy
        must stay the modular one
    :return: the model, with ``release_import`` recording the source
    """
    weights = read_release(policy_path, reward_path)
    model = ImagineDDPG("ImaginePolicy", env, **model_kwargs)
    policy = model.policy
    assert isinstance(policy, ImaginePolicy)
    if policy.architecture != "modular":
        raise ValueError("the release's agent is the modular policy: keep the default policy_kwargs")
    vec_env = model.get_env()
    assert vec_env is not None

    def attribute(name: str) -> Any:
        return vec_env.get_attr(name, indices=[0])[0]

    layout = attribute("state_layout")
    slots = slot_order(attribute("object_types"), layout["body_features"], layout["object_features"])
    words = word_order(attribute("vocabulary"))
    if len(words) != REWARD_SHAPES["lstm.weight_ih_l0"][1]:
        raise ValueError(
            f"the env's vocabulary has {len(words)} ids; the release's LSTM reads {REWARD_SHAPES['lstm.weight_ih_l0'][1]}"
        )
    _load(policy.actor, weights.actor, ACTOR_LAYOUT, slots, words)
    policy.actor_target.load_state_dict(policy.actor.state_dict())
    # Loading bumps R's version: the goal embeddings cached by the actor and critic are recomputed.
    _load(policy.reward_network, weights.reward, REWARD_LAYOUT, slots, words)
    train_goals = list(attribute("train_goals"))
    repertoire = GoalRepertoire()
    repertoire.hear(train_goals)
    setattr(model, GoalRepertoire.ATTRIBUTE, repertoire.to_dict())
    setattr(
        model,
        RELEASE_ATTRIBUTE,
        {
            "policy": Path(policy_path).name,
            "reward": Path(reward_path).name,
            "source": "the IMAGINE reference release of 2020 (Flowers Team, MIT licence)",
            "critic": "fresh: the release ships no critic",
            "known_goals": f"the {len(train_goals)} train goals; no imagined goals (the release saves none)",
        },
    )
    return model
