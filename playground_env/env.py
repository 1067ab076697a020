"""The Playground as a gymnasium environment."""

from __future__ import annotations

import pickle
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from playground_env.grammar import (
    EXTRA_DESCRIPTIONS,
    MAX_SENTENCE_LENGTH,
    NEVER_TRUE,
    TEST_FAMILIES,
    TEST_GOALS,
    TRAIN_GOALS,
    VOCABULARY,
    VOCABULARY_SIZE,
    encode_goal,
    goal_ids_index,
    holds_index,
    holds_one,
    sentence_index,
    true_sentences,
    validate_goal,
)
from playground_env.objects import (
    EPISODE_CONSTANT_FEATURES,
    EPISODE_LENGTH,
    OBJECT_TYPES,
    OBS_FEATURES,
    STATE_FEATURES,
    STATE_LAYOUT,
    SceneObject,
    observe,
)
from playground_env.physics import PlaygroundWorld
from playground_env.social_partner import SP_MODES, SocialPartner, check_presence, custom_scene


class PlaygroundEnv(gym.Env):
    """
    ## Description
    The Playground of IMAGINE (Karch, Lair, Colas et al., 2020, "Language-Goal Imagination to
    Foster Creative Exploration in Deep RL", Supp. Section 7): a continuous 2D world
    where an agent moves, grasps objects and makes animals and plants grow by bringing them food or
    water. Each episode the agent chooses a goal sentence; a hard-coded social partner (SP) sets up a
    scene where the goal is achievable (the goal's object, and a supply for ``grow`` goals, among
    random objects), and at the end of the episode describes in words what the agent did.

    ## Mission Space
    Goals are sentences of at most 4 words (``living_thing`` is one word):
    - ``go <zone>``, zone in left, right, top, bottom, top left, top right, bottom left, bottom right, center;
    - ``grasp <colour|any> <type|category>`` and ``grasp any <colour> thing``;
    - ``grow <colour|any> <animal or plant type|living_thing|animal|plant>`` and ``grow any <colour> thing``.
    Colours are red, blue and green; there are 32 types in 4 categories (animal, plant, furniture,
    supply) plus ``living_thing`` = animal or plant. The 255 achievable sentences split into 191
    train sentences (the only ones the SP utters) and 64 test sentences (``TEST_GOALS``, split into the paper's
    families T1-T5, ``env.test_families``). Extra
    sentences ``attempted grow ...`` (furniture touched by a supply) are never goals, only tracked.

    ## Action Space
    ``Box(-1, 1, (3,), float32)``: a[0:2] moves the agent by 0.15 a[0:2]; a[2] > 0 closes the
    gripper, otherwise it opens. Actions are clipped; NaN or a wrong shape raises ``ValueError``.

    ## Observation Space
    A ``Dict`` in the goal-env convention:
    - ``observation``: Box(240,) float32, s_t = [o_t, o_t - o_0], where o_t (120) is the body (x, y,
      gripper +1 closed / -1 open) and 3 objects of 39 features each (type one-hot in
      ``OBJECT_TYPES`` order, x, y, size, r, g, b, held +1 / -1); see ``playground_env.objects`` for
      the layout constants (``env.state_layout`` gives them to an agent). ``env.episode_constant_features``
      lists the 210 indices (object types and colours, and their zero changes) that keep one value for a
      whole episode.
    - ``achieved_goal``: the same 240 values, what a reward function reads.
    - ``desired_goal``: MultiDiscrete([51] * 4), the goal's word ids in ``VOCABULARY``, padded with 0.

    ## Rewards
    The oracle's: 0.0 when the desired goal holds in the new state, else -1.0; ``compute_reward`` is
    the same test, vectorised. An IMAGINE agent never learns from it (it learns its own reward from
    the SP's descriptions); it is there for baselines and evaluation.

    ## Starting State
    The agent at (0, 0) with the gripper open; 3 objects of diameter U[0.2, 0.3] at positions drawn
    uniformly in [-1, 1]^2, pairwise at least 0.3 apart. The goal comes from ``options["goal"]`` or
    from the goal pool (``set_goal_pool``, by default the 191 train sentences, uniformly). The
    social partner picks the objects for the goal, unless ``options["scene"]`` names them, as
    (type, colour) pairs, e.g. ``[("rose", "red"), ("water", "blue"), ("food", "green")]`` (for
    evaluations such as the paper's behavioural adaptation; sizes and positions stay random).

    ## Episode End
    Never terminated; truncated after 50 steps. The last step's ``info`` carries the SP's feedback:
    ``descriptions`` (true train sentences, sorted), ``sp_present``, ``negative_descriptions``
    (``one_pos_one_neg`` mode only) and ``oracle_descriptions`` (every true sentence of train, test
    and extra, for evaluation only). Every step's ``info`` has ``goal`` and ``is_success``.

    ## Arguments
    ```python
    import gymnasium as gym
    import playground_env

    env = gym.make("Playground-v1", render_mode="rgb_array", sp_presence=1.0, sp_mode="exhaustive")
    obs, info = env.reset(seed=0, options={"goal": "grasp red cat"})
    ```
    - ``render_mode``: None, ``"rgb_array"`` or ``"human"`` (needs ``pip install "sb3-imagine[render]"``).
    - ``sp_presence``: probability that the SP speaks in an episode (the paper, Supp. Section 10); ``set_sp_presence``
      changes it.
    - ``sp_mode``: ``"exhaustive"`` (default) or ``"one_pos_one_neg"``.
    - ``shuffle_objects``: shuffle the scene order (default False: goal object, its supply, then random objects).

    ## Version History
    - v1: the reference Playground of 2020 on gymnasium 1.x, with pymunk contacts. Before the package's first release
      two of v1's mechanics changed to the reference release's: a held object is clipped to the agent's
      [-1.2, 1.2]^2 (was the placement area [-1, 1]^2, which left it behind the agent near the edge), and a living
      thing grows by 0.04 for each supply in contact, checked one after another (was once per step). The id stayed
      v1 as nothing was released; the runs committed under ``results/runs/`` were made with the earlier mechanics.
      The start-state curricula of grow episodes (``held_supply_prob``, ``fetched_supply_prob``, ``near_supply_prob``:
      the supply in hand, the fetch done, or the agent beside the supply), which were off by default, left the env:
      every episode starts as in the paper's Playground. They did not help (docs/defaults.md keeps their runs); the
      package at commit a31603b has them.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}  # noqa: RUF012 (gymnasium's convention)

    def __init__(
        self,
        render_mode: str | None = None,
        sp_presence: float = 1.0,
        sp_mode: str = "exhaustive",
        shuffle_objects: bool = False,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; choose None or one of {self.metadata['render_modes']}")
        if sp_mode not in SP_MODES:
            raise ValueError(f"unknown sp_mode {sp_mode!r}; choose one of {SP_MODES}")
        if render_mode is not None:
            from playground_env.render import require_pygame

            require_pygame()  # now, not at the first frame, after a model may have taken a minute to load
        self.render_mode = render_mode
        self.social_partner = SocialPartner(presence=sp_presence, mode=sp_mode, shuffle_objects=shuffle_objects)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        # Every feature and every change since reset lies in [-2.4, 2.4] (positions in [-1.2, 1.2]).
        state_space = spaces.Box(-2.4, 2.4, shape=(STATE_FEATURES,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "observation": state_space,
                "achieved_goal": state_space,
                "desired_goal": spaces.MultiDiscrete([VOCABULARY_SIZE] * MAX_SENTENCE_LENGTH),
            }
        )
        # What an agent may know about the language: the words, never the split.
        self.vocabulary = VOCABULARY
        # Indices of the state that never change within an episode (object types and colours).
        self.episode_constant_features = EPISODE_CONSTANT_FEATURES
        self.world = PlaygroundWorld()
        self._goal_pool: tuple[str, ...] = TRAIN_GOALS
        self._goal_weights: np.ndarray | None = None
        self.goal = ""
        self._goal_ids = encode_goal("")
        self._goal_index = NEVER_TRUE
        self._initial = np.zeros(OBS_FEATURES)
        self._n_steps = 0
        self._descriptions: list[str] | None = None
        self._renderer: Any = None

    # ------------------------------------------------------------------------------------------------
    # Gymnasium API
    # ------------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict]:
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"goal", "scene"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; the options are 'goal' and 'scene'")
        self.goal = validate_goal(options["goal"]) if "goal" in options else self._draw_goal()
        self._goal_ids = encode_goal(self.goal)
        self._goal_index = int(sentence_index([self.goal])[0])
        if "scene" in options:
            objects = custom_scene(options["scene"], self.np_random)
        else:
            objects = self.social_partner.organise_scene(self.goal, self.np_random)
        self.world.reset(objects)
        self._initial = self._body_and_objects()
        self._n_steps = 0
        self._descriptions = None
        obs = self._get_obs()
        if self.render_mode == "human":
            self.render()
        return obs, self._get_info(obs)

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        self.world.step(_check_action(action))
        self._n_steps += 1
        obs = self._get_obs()
        info = self._get_info(obs)
        truncated = self._n_steps >= EPISODE_LENGTH
        if truncated:
            info.update(self._end_of_episode_info(obs["achieved_goal"]))
        if self.render_mode == "human":
            self.render()
        return obs, 0.0 if info["is_success"] else -1.0, False, truncated, info

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any = None) -> np.ndarray:
        """The oracle's reward, 0.0 if the goal (word ids) holds in the state, else -1.0; batched over a leading axis."""
        states, goals = np.asarray(achieved_goal), np.asarray(desired_goal)
        single = states.ndim == 1
        true = holds_index(np.atleast_2d(states), goal_ids_index(np.atleast_2d(goals)))
        rewards = np.where(true, 0.0, -1.0)
        return rewards[0] if single else rewards

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human' to the env")
            return None
        from playground_env.render import Renderer, draw_scene

        frame = draw_scene(
            self.world.objects, self.world.agent_position, self.world.gripper_closed, self.goal, self._descriptions
        )
        if self.render_mode == "rgb_array":
            return frame
        if self._renderer is None:
            self._renderer = Renderer(fps=self.metadata["render_fps"])
        self._renderer.show(frame)
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------------------------------------
    # Goals and the social partner
    # ------------------------------------------------------------------------------------------------
    def set_goal_pool(self, goals: Sequence[str], weights: Sequence[float] | None = None) -> None:
        """Goals (and optional sampling weights) for resets without a goal option; an empty pool means the empty goal.

        This is how an agent in another process steers auto-reset episodes: ``vec_env.env_method("set_goal_pool", goals)``.
        """
        goals = tuple(validate_goal(g) for g in goals)
        if weights is None:
            self._goal_weights = None
        else:
            w = np.asarray(weights, dtype=np.float64)
            if w.shape != (len(goals),) or not np.all(np.isfinite(w)) or np.any(w < 0) or (len(goals) and w.sum() <= 0):
                raise ValueError(
                    f"weights must be {len(goals)} finite non-negative numbers with a positive sum, got {weights!r}"
                )
            self._goal_weights = w / w.sum() if len(goals) else None
        self._goal_pool = goals

    @property
    def goal_pool(self) -> tuple[str, ...]:
        return self._goal_pool

    def set_sp_presence(self, presence: float) -> None:
        """Change the probability that the SP speaks (e.g. feedback in the first episodes only, Supp. Section 10)."""
        self.social_partner.presence = check_presence(presence)

    @property
    def train_goals(self) -> tuple[str, ...]:
        return TRAIN_GOALS

    @property
    def test_goals(self) -> tuple[str, ...]:
        return TEST_GOALS

    @property
    def extra_descriptions(self) -> tuple[str, ...]:
        return EXTRA_DESCRIPTIONS

    @property
    def test_families(self) -> dict[str, tuple[str, ...]]:
        """The paper's test families T1-T5 (Table 1), a partition of :attr:`test_goals`; for evaluation only."""
        return dict(TEST_FAMILIES)

    @property
    def state_layout(self) -> dict[str, int]:
        """Where the body and the objects sit in s_t (``body_features``, ``n_objects``, ``object_features``, and inside
        an object block ``position_offset`` and ``size_offset``), for an agent that reads states without this package."""
        return dict(STATE_LAYOUT)

    @property
    def object_types(self) -> tuple[str, ...]:
        """The type named by each position of an object's type one-hot, which opens its block in o_t (``OBJECT_TYPES``),
        for an agent that maps weights trained on another order (``sb3_imagine.release``)."""
        return OBJECT_TYPES

    @property
    def objects(self) -> list[SceneObject]:
        return self.world.objects

    # ------------------------------------------------------------------------------------------------
    # Snapshots, for resuming a training run exactly
    # ------------------------------------------------------------------------------------------------
    def get_state(self) -> bytes:
        """A snapshot of everything that decides what the env does next, as bytes.

        The scene and its physics, the goal, the step count, the goal pool and its weights, the social
        partner's settings and ``np_random``; not the render mode or window. :meth:`set_state` puts it
        back, in this env or in another one (through ``VecEnv.env_method``, also in a ``SubprocVecEnv``
        worker). Wrappers keep their own counters (``TimeLimit``): snapshot between episodes, as
        ``sb3_imagine.checkpoint`` does.
        """
        return pickle.dumps({key: value for key, value in self.__dict__.items() if key not in _NOT_IN_SNAPSHOTS})

    def set_state(self, state: bytes) -> None:
        """Put back a :meth:`get_state` snapshot (unpickled: only restore snapshots you made yourself)."""
        self.__dict__.update(pickle.loads(state))

    def _draw_goal(self) -> str:
        if not self._goal_pool:
            return ""
        return self._goal_pool[int(self.np_random.choice(len(self._goal_pool), p=self._goal_weights))]

    def _end_of_episode_info(self, final_state: np.ndarray) -> dict[str, Any]:
        feedback = self.social_partner.describe(final_state, self.np_random)
        self._descriptions = feedback.descriptions
        info: dict[str, Any] = {
            "descriptions": feedback.descriptions,
            "sp_present": feedback.present,
            "oracle_descriptions": true_sentences(final_state),
        }
        if self.social_partner.mode == "one_pos_one_neg":
            info["negative_descriptions"] = feedback.negatives
        return info

    # ------------------------------------------------------------------------------------------------
    # Observations
    # ------------------------------------------------------------------------------------------------
    def _body_and_objects(self) -> np.ndarray:
        return observe(self.world.agent_position, self.world.gripper_closed, self.world.objects)

    def _get_obs(self) -> dict[str, np.ndarray]:
        current = self._body_and_objects()
        state = np.concatenate([current, current - self._initial]).astype(np.float32)
        return {"observation": state, "achieved_goal": state.copy(), "desired_goal": self._goal_ids.copy()}

    def _get_info(self, obs: dict[str, np.ndarray]) -> dict[str, Any]:
        success = holds_one(obs["achieved_goal"], self._goal_index)
        return {"goal": self.goal, "is_success": success}


# What a snapshot leaves out: how the env is displayed, not what it does.
_NOT_IN_SNAPSHOTS = frozenset({"render_mode", "_renderer", "spec"})


def _check_action(action: Any) -> np.ndarray:
    action = np.asarray(action, dtype=np.float64)
    if action.shape != (3,):
        raise ValueError(f"an action must have shape (3,) (dx, dy, gripper), got shape {action.shape}")
    if not np.all(np.isfinite(action)):
        raise ValueError(f"an action must be finite, got {action.tolist()}")
    return action
