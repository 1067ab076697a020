"""The library's defaults as a script reads them, so that each value is written once: in the signature of the class
that takes it.

``examples/train_imagine.py`` exposes ``ImagineDDPG``'s, ``ImaginePolicy``'s, ``ImagineReplayBuffer``'s,
``LearnedRewardCallback``'s and the env's keyword arguments as flags (:mod:`sb3_imagine.run_settings`); their defaults
come from here, and the reward fit's from :class:`sb3_imagine.reward.trainer.RewardFitConfig`.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any


def defaults_of(function: Callable[..., Any]) -> dict[str, Any]:
    """The default of every keyword argument of ``function`` (a class: of its constructor), by name.

    >>> from sb3_imagine import ImagineDDPG
    >>> defaults_of(ImagineDDPG)["batch_size"]
    1536
    """
    parameters = inspect.signature(function).parameters.values()
    return {p.name: p.default for p in parameters if p.default is not inspect.Parameter.empty}


__all__ = ["defaults_of"]
