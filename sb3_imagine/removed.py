"""The options that left the package, as saved models, pickled replay buffers and run folders may still name them.

Each was measured and lost against the defaults (docs/defaults.md keeps its runs). The package at :data:`COMMIT` has
every one of them and reproduces those runs. A saved file that names one at the value that is the package's
behaviour now (the value in these tables) loads without it: :meth:`sb3_imagine.ImagineDDPG.load`, a replay buffer's
unpickling and ``train_imagine.py --resume`` drop it. Another value is refused where the model would not act or train
as it did (its networks, a run's settings), and dropped with a warning where only its further training changes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

COMMIT = "a31603b"
"""The last commit whose package has every option below (docs/defaults.md reproduces their runs with it)."""

ANY_VALUE = object()
"""In the tables below: an option that changed nothing on its own, dropped whatever its value."""

MODEL_ATTRIBUTES: dict[str, Any] = {"imitation_weight": 0.0, "random_gripper_prob": 1.0, "target_update_interval": None}
"""``ImagineDDPG`` keywords, saved as attributes of the model; they act on training only."""

POLICY_KWARGS: dict[str, Any] = {"goal_encoder": "reward", "normalize_goals": False}
"""``ImaginePolicy`` keywords, saved in the model's ``policy_kwargs``; they shape the networks or how they act."""

BUFFER_KWARGS: dict[str, Any] = {
    "future_fraction": 0.0,
    "n_steps": 1,
    "gamma": ANY_VALUE,  # the discount of the n-step return
    "positive_choice": "uniform",
}
"""``ImagineReplayBuffer`` keywords, saved in the model's ``replay_buffer_kwargs`` and as attributes of a pickled
buffer; they act on training only."""

SETTINGS: dict[str, Any] = {
    "future_fraction": 0.0,
    "n_steps": 1,
    "imitation_weight": 0.0,
    "positive_choice": "uniform",
    "random_gripper_prob": 1.0,
    "target_update_interval": None,
    "n_critics": 1,
    "goal_encoder": "reward",
    "normalize_goals": False,
    "held_supply_prob": 0.0,
    "fetched_supply_prob": 0.0,
    "near_supply_prob": 0.0,
    "subgoal_chaining": False,
    "goal_selection": "uniform",
}
"""``examples/train_imagine.py`` flags, as a run's ``args.json`` and its checkpoints' ``settings.json`` keep them."""


def differing(saved: Mapping[str, Any], removed: Mapping[str, Any]) -> dict[str, Any]:
    """The options of ``removed`` that ``saved`` holds at another value than the package's behaviour now."""
    return {
        name: value
        for name, value in saved.items()
        if name in removed and removed[name] is not ANY_VALUE and value != removed[name]
    }


def without(saved: Mapping[str, Any], removed: Mapping[str, Any]) -> dict[str, Any]:
    """``saved`` without the options of ``removed``."""
    return {name: value for name, value in saved.items() if name not in removed}


def named(options: Mapping[str, Any]) -> str:
    """``options`` as keywords, for a message: ``future_fraction=0.25, n_steps=3``."""
    return ", ".join(f"{name}={value!r}" for name, value in options.items())


__all__ = [
    "ANY_VALUE",
    "BUFFER_KWARGS",
    "COMMIT",
    "MODEL_ATTRIBUTES",
    "POLICY_KWARGS",
    "SETTINGS",
    "differing",
    "named",
    "without",
]
