"""Checkpoints that resume a training run exactly, written so that a crash never leaves a torn file.

A checkpoint is a folder, written whole under a temporary name and renamed into place:

- ``model.zip``: ``model.save`` (the policy with the language encoder and R, the optimisers, the counters,
  the last observation and the goal repertoire); it loads on its own with ``ImagineDDPG.load``;
- ``replay_buffer.pkl``: ``model.save_replay_buffer``;
- ``state.pkl``: the rest of what decides what the run does next: the callbacks' states (reward memory,
  the reward fit's optimiser, imagination, counters), every random generator (Python's, NumPy's,
  torch's, the exploration's, the action space's), every env's snapshot (``get_state``) and the replay
  buffer's decision cache;
- ``settings.json``, when given: the run's settings (``train_imagine.py``'s arguments), so that a run whose
  ``args.json`` is lost still resumes.

:func:`load_checkpoint` rebuilds the model and puts all of it back, so that a run stopped at a checkpoint
and trained on ends bit-identical to one never stopped (README, "Stopping and resuming");
:func:`load_checkpoint_model` loads only the model, its replay buffer and R's decision cache, to inspect them.
:class:`EpisodeCheckpointCallback` takes them between rounds of updates, at the end of training and on
SIGTERM or SIGINT (Ctrl-C), and names the newest in ``<save_path>/latest``.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import random
import re
import shutil
import signal
import tempfile
import threading
import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import GymEnv, TrainFrequencyUnit

from sb3_imagine.buffers import ImagineReplayBuffer
from sb3_imagine.clock import TrainingClock
from sb3_imagine.policies import ImaginePolicy
from sb3_imagine.reward.network import RewardNetwork

CHECKPOINT_FILES = ("model.zip", "replay_buffer.pkl", "state.pkl")
SETTINGS_FILE = "settings.json"  # optional, beside CHECKPOINT_FILES
LATEST = "latest"  # the file naming the newest checkpoint folder
_FORMAT = 1  # of state.pkl
_STATE_KEYS = ("algorithm", "callbacks", "random", "envs", "decision_cache")  # what state.pkl holds beside its format
_TEMP_SUFFIX = ".tmp"  # every temporary name in a checkpoint folder ends so; stale ones are removed


# ---------------------------------------------------------------------------------------------------
# Files that appear whole or not at all
# ---------------------------------------------------------------------------------------------------
def _default_mode(directory: bool = False) -> int:
    """The mode ``open`` (0o666) or ``mkdir`` (0o777) gives under the process's umask: 0o644 / 0o755 with 022."""
    umask = os.umask(0)
    os.umask(umask)
    return (0o777 if directory else 0o666) & ~umask


def _fsync(path: Path) -> None:
    # A directory is fsynced so that the names in it (a rename) reach the disk too.
    descriptor = os.open(path, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def _remove_stale(folder: Path, pattern: str) -> None:
    """Remove what earlier, interrupted writes left under ``folder`` (one writer per folder: train_imagine.py's)."""
    for path in folder.glob(pattern):
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)


def save_atomically(model: BaseAlgorithm, path: str | os.PathLike) -> Path:
    """``model.save(path)`` through a temporary file, fsync and a rename, so a crash never leaves a torn file.

    The file gets the mode ``model.save`` gives (0o644 under the usual umask); temporary files that an
    interrupted earlier save left beside it are removed first.

    :return: the path written (with its ``.zip`` suffix)
    """
    path = Path(path)
    if path.suffix != ".zip":
        path = path.with_name(path.name + ".zip")
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale(path.parent, f".{path.stem}.*.zip")
    with tempfile.NamedTemporaryFile(dir=path.parent, prefix=f".{path.stem}.", suffix=".zip", delete=False) as tmp:
        tmp_path = Path(tmp.name)
    try:
        model.save(tmp_path)
        os.chmod(tmp_path, _default_mode())
        _fsync(tmp_path)
        os.replace(tmp_path, path)
        _fsync(path.parent)
    finally:
        tmp_path.unlink(missing_ok=True)
    return path


def write_text_atomically(path: Path, text: str) -> None:
    """``path.write_text(text)`` through a temporary file beside it, fsync and a rename: a crash or a full disk
    leaves the old file or the new one, never part of one (nor the temporary file, when the write fails)."""
    with tempfile.NamedTemporaryFile("w", dir=path.parent, prefix=f".{path.name}.", suffix=_TEMP_SUFFIX, delete=False) as tmp:
        tmp_path = Path(tmp.name)
        try:
            tmp.write(text)
            tmp.flush()
            os.fsync(tmp.fileno())
        except BaseException:
            tmp_path.unlink(missing_ok=True)
            raise
    try:
        os.chmod(tmp_path, _default_mode())
        os.replace(tmp_path, path)
    finally:
        tmp_path.unlink(missing_ok=True)
    _fsync(path.parent)


@contextlib.contextmanager
def _atomic_folder(path: Path) -> Iterator[Path]:
    """Yield an empty temporary folder; on success its files are fsynced and it is renamed to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale(path.parent, f".*{_TEMP_SUFFIX}")
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=_TEMP_SUFFIX))
    try:
        yield tmp
        for file in tmp.iterdir():
            os.chmod(file, _default_mode())
            _fsync(file)
        os.chmod(tmp, _default_mode(directory=True))
        _fsync(tmp)
        if path.exists():  # the same checkpoint again (a rename cannot replace a folder that holds files)
            old = path.with_name(f".{path.name}.old{_TEMP_SUFFIX}")
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old)
        else:
            os.replace(tmp, path)
        _fsync(path.parent)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# ---------------------------------------------------------------------------------------------------
# Saving and loading
# ---------------------------------------------------------------------------------------------------
def save_checkpoint(
    model: OffPolicyAlgorithm,
    path: str | os.PathLike,
    callbacks: Sequence[BaseCallback] = (),
    settings: Mapping[str, Any] | None = None,
) -> Path:
    """Write the checkpoint folder ``path`` (see the module's docstring), atomically.

    Take it between rounds of updates with no episode in progress (:class:`EpisodeCheckpointCallback` does):
    the envs' wrappers and SB3's rollout are not in it.

    :param model: the model, training with an ``ImagineReplayBuffer`` on envs that have ``get_state`` (Playground-v1)
    :param path: the folder to write (replaced if it exists)
    :param callbacks: callbacks whose ``state_dict()`` to keep; give the same ones, in the same order, to
        :func:`load_checkpoint`
    :param settings: the run's settings (JSON-serialisable), written as ``settings.json``
    :return: ``path``
    """
    buffer, env = model.replay_buffer, model.get_env()
    if not isinstance(buffer, ImagineReplayBuffer) or env is None:
        raise ValueError("save_checkpoint needs a model with its env and an ImagineReplayBuffer (ImagineDDPG has both)")
    if buffer.n_episodes_in_progress:
        raise RuntimeError(
            f"{buffer.n_episodes_in_progress} episodes are in progress: a checkpoint is taken between episodes (a "
            "rollout of SB3 must end with its episodes: train_freq a whole number of episodes per env)"
        )
    stateless = [type(callback).__name__ for callback in callbacks if not hasattr(callback, "state_dict")]
    if stateless:
        raise ValueError(f"callbacks {stateless} have no state_dict(): keep only the callbacks that hold training state")
    try:
        env_states = env.env_method("get_state")
    except AttributeError as error:
        raise ValueError(
            "an exact checkpoint needs envs with get_state() and set_state(state) (Playground-v1 has them)"
        ) from error
    state = {
        "format": _FORMAT,
        "algorithm": type(model),
        "callbacks": [(type(callback).__name__, callback.state_dict()) for callback in callbacks],  # type: ignore[attr-defined]
        "random": _random_states(model),
        "envs": env_states,
        "decision_cache": _decision_cache(buffer),
    }
    path = Path(path)
    with _atomic_folder(path) as tmp:
        model.save(tmp / "model.zip")
        model.save_replay_buffer(tmp / "replay_buffer.pkl")
        with (tmp / "state.pkl").open("wb") as file:
            pickle.dump(state, file, protocol=pickle.HIGHEST_PROTOCOL)
        if settings is not None:
            (tmp / SETTINGS_FILE).write_text(json.dumps(dict(settings), default=str, indent=2))
    return path


class CorruptCheckpointError(ValueError):
    """A file of a checkpoint folder that does not load: torn (a crash, a full disk) or garbled.

    :param file: the file
    :param reason: why it does not load (the error it gave)
    """

    def __init__(self, file: Path, reason: str) -> None:
        super().__init__(f"{file} does not load ({reason})")
        self.file = file
        self.reason = reason


@contextlib.contextmanager
def _loading(file: Path) -> Iterator[None]:
    """Report any failure to read ``file`` as a :class:`CorruptCheckpointError` naming it.

    A torn or garbled file fails in as many ways as its readers have (pickle, zipfile, torch, SB3's own asserts):
    within this block, whatever the error, it is the file that does not load.
    """
    try:
        yield
    except Exception as error:
        raise CorruptCheckpointError(
            file, f"{type(error).__name__}: {error}" if str(error) else type(error).__name__
        ) from error


# A checkpoint's state.pkl names classes by module path: modules and classes that moved since checkpoints were first
# written are found where they are now, so a run checkpointed before a move still resumes after it.
_MOVED_MODULES = {
    "sb3_imagine.reward_memory": "sb3_imagine.reward.memory",
    "sb3_imagine.reward_trainer": "sb3_imagine.reward.trainer",
    "sb3_imagine.neural_or": "sb3_imagine.reward.neural_or",
}
_MOVED_CLASSES = {("sb3_imagine.reward", "RewardMetrics"): "sb3_imagine.reward.trainer"}  # (old module, name) -> module


class _StateUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        module = _MOVED_MODULES.get(module, module)
        return super().find_class(_MOVED_CLASSES.get((module, name), module), name)


def read_checkpoint_state(path: str | os.PathLike) -> dict[str, Any]:
    """The ``state.pkl`` of a complete :func:`save_checkpoint` folder (classes that moved since are found where they are now).

    :param path: the checkpoint folder
    :return: the state, with ``"callbacks"`` as (class name, :meth:`state_dict`) pairs in the saved order
    """
    path = Path(path)
    missing = [name for name in CHECKPOINT_FILES if not (path / name).exists()]
    if missing:
        raise FileNotFoundError(f"{path} is not a complete checkpoint: it lacks {', '.join(missing)}")
    with (path / "state.pkl").open("rb") as file, _loading(path / "state.pkl"):
        state = _StateUnpickler(file).load()
        if not isinstance(state, dict):
            raise TypeError(f"it holds a {type(state).__name__}, not a checkpoint's state")
    if state.get("format") != _FORMAT:
        if "format" not in state:
            raise CorruptCheckpointError(path / "state.pkl", "a dict without 'format'")
        raise ValueError(f"{path} was written in checkpoint format {state['format']}; this version reads {_FORMAT}")
    problem = _state_problem(state)
    if problem is not None:
        raise CorruptCheckpointError(path / "state.pkl", problem)
    return state


def _state_problem(state: dict[str, Any]) -> str | None:
    """What makes a dict of this format's number not a checkpoint's state (garbled, or written by something else)."""
    missing = [key for key in _STATE_KEYS if key not in state]
    if missing:
        return f"a dict without {', '.join(map(repr, missing))}"
    if not (isinstance(state["algorithm"], type) and issubclass(state["algorithm"], BaseAlgorithm)):
        return f"its 'algorithm' is {state['algorithm']!r}, not an SB3 algorithm class"
    callbacks = state["callbacks"]
    if not isinstance(callbacks, list) or not all(
        isinstance(entry, tuple) and len(entry) == 2 and isinstance(entry[0], str) for entry in callbacks
    ):
        return "its 'callbacks' are not (class name, state) pairs"
    if not isinstance(state["envs"], list):
        return "its 'envs' are not a list of env snapshots"
    if not isinstance(state["random"], dict):
        return "its 'random' is not a dict of generator states"
    return None


def load_checkpoint(
    path: str | os.PathLike, env: GymEnv, callbacks: Sequence[BaseCallback] = (), device: th.device | str = "auto"
) -> OffPolicyAlgorithm:
    """The model of a :func:`save_checkpoint` folder, with everything that decides its future put back.

    Train on with ``model.learn(more_steps, callback=..., reset_num_timesteps=False)`` and the same
    callbacks: it continues as the saved run would have. The envs are reset, then set to their snapshots. Like
    SB3's ``load``, this unpickles the checkpoint's files: load only checkpoints you trust.

    :param path: the checkpoint folder (e.g. :func:`latest_checkpoint`)
    :param env: envs built as the run's were (same id, number and settings)
    :param callbacks: the callbacks given to :func:`save_checkpoint`, built with the run's settings, in the same order
    :param device: torch device of the model
    :raises CorruptCheckpointError: naming the file that does not load
    """
    path = Path(path)
    state = read_checkpoint_state(path)
    saved_names = [name for name, _ in state["callbacks"]]
    names = [type(callback).__name__ for callback in callbacks]
    if names != saved_names:
        raise ValueError(f"{path} holds the states of callbacks {saved_names}, got {names}: pass the same, in that order")
    model = _load_model(path, state, env, device)
    vec_env = model.get_env()
    assert vec_env is not None  # load wrapped the env it was given
    if len(state["envs"]) != vec_env.num_envs:
        raise ValueError(f"{path} was taken with {len(state['envs'])} envs, got {vec_env.num_envs}")
    # After the load, which seeded the global generators and rebuilt the exploration one.
    _set_random_states(model, state["random"])
    vec_env.reset()  # the wrappers want a reset before a step; the snapshots then overwrite what it drew
    for index, env_state in enumerate(state["envs"]):
        vec_env.env_method("set_state", env_state, indices=[index])
    for callback, (_, callback_state) in zip(callbacks, state["callbacks"], strict=True):
        callback.load_state_dict(callback_state)  # type: ignore[attr-defined]
    return model


def load_checkpoint_model(path: str | os.PathLike, env: GymEnv, device: th.device | str = "auto") -> OffPolicyAlgorithm:
    """The model of a :func:`save_checkpoint` folder with its replay buffer and R's decision cache, to inspect it.

    Unlike :func:`load_checkpoint`, it leaves the random generators, the envs and the callbacks as they are: what
    the model samples and does from here is not what the saved run would have done. Like SB3's ``load``, this
    unpickles the checkpoint's files: load only checkpoints you trust.

    :param path: the checkpoint folder
    :param env: an env (or envs) of the run's id and settings
    :param device: torch device of the model
    """
    path = Path(path)
    return _load_model(path, read_checkpoint_state(path), env, device)


def _load_model(path: Path, state: dict[str, Any], env: GymEnv, device: th.device | str) -> OffPolicyAlgorithm:
    # Open files, not paths: SB3 retries a missing path with its suffix added and names "model.zip.zip".
    with (path / "model.zip").open("rb") as file, _loading(path / "model.zip"):
        model = state["algorithm"].load(file, env=env, device=device, force_reset=False)
    with (path / "replay_buffer.pkl").open("rb") as file, _loading(path / "replay_buffer.pkl"):
        model.load_replay_buffer(file, truncate_last_traj=False)
    network = model.policy.reward_network if isinstance(model.policy, ImaginePolicy) else None
    _restore_decision_cache(model.replay_buffer, state["decision_cache"], network)
    return model


def _decision_cache(buffer: ImagineReplayBuffer) -> dict[str, Any]:
    """The decision bits of the stored episodes and the scorer version they hold for; the pickled buffer leaves them
    out. Rescoring after a load would give the same bits but for float rounding at exactly 0.5, which depends on how
    states are grouped into matrix products: keeping them is what makes a resumed run bit-identical."""
    n_stored = min(buffer.n_allocated, buffer.n_slots)
    return {**buffer.decisions.state_dict(n_stored), "scorer_version": buffer.scorer_version}


def _restore_decision_cache(buffer: ImagineReplayBuffer, cache: dict[str, Any], network: RewardNetwork | None) -> None:
    """Put back the bits of :func:`_decision_cache`, which ``network`` computed (it is attached here, whatever its
    ``version`` now): the episodes scored at the saved scorer version count as scored at the current one."""
    if network is not None:
        buffer.attach_reward_network(network)
    if cache["scorer_version"] is not None:
        current = buffer.scorer_version
        assert current is not None
        buffer.decisions.load_state_dict(cache, cache["scorer_version"], current)


def latest_checkpoint(folder: str | os.PathLike) -> Path | None:
    """The checkpoint that ``<folder>/latest`` names, or None if there is none.

    :raises FileNotFoundError: if ``latest`` is garbled or names no complete checkpoint of ``folder``
    """
    pointer = Path(folder) / LATEST
    if not pointer.exists():
        return None
    try:
        name = pointer.read_text().strip()
    except UnicodeDecodeError:
        raise FileNotFoundError(f"{pointer} is garbled (not a checkpoint folder's name)") from None
    path = Path(folder) / name
    if Path(name).name != name or not is_complete(path):  # a name, not a path out of folder
        raise FileNotFoundError(f"{pointer} names {name!r}, which is not a complete checkpoint of {folder}")
    return path


def list_checkpoints(folder: str | os.PathLike, name_prefix: str = "model") -> list[tuple[int, Path]]:
    """(episodes, folder) of the checkpoint folders :class:`EpisodeCheckpointCallback` wrote in ``folder``, oldest
    first, complete or not (older ones keep ``model.zip`` only); whatever ``latest`` says."""
    pattern = re.compile(rf"{re.escape(name_prefix)}_(\d+)_episodes")
    found = [(int(m.group(1)), p) for p in Path(folder).glob("*") if (m := pattern.fullmatch(p.name)) and p.is_dir()]
    return sorted(found)


def is_complete(path: str | os.PathLike) -> bool:
    """Whether a checkpoint folder holds every file resuming needs (:data:`CHECKPOINT_FILES`)."""
    return all((Path(path) / name).is_file() for name in CHECKPOINT_FILES)


def _random_states(model: BaseAlgorithm) -> dict[str, Any]:
    exploration = getattr(model, "exploration_rng", None)  # ImagineDDPG's
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),  # noqa: NPY002 (SB3 seeds NumPy's global generator)
        "torch": th.get_rng_state(),
        "cuda": th.cuda.get_rng_state_all() if th.cuda.is_available() else [],
        "action_space": model.action_space.np_random.bit_generator.state,
        "exploration": None if exploration is None else exploration.bit_generator.state,
    }


def _set_random_states(model: BaseAlgorithm, states: dict[str, Any]) -> None:
    random.setstate(states["python"])
    np.random.set_state(states["numpy"])  # noqa: NPY002
    th.set_rng_state(states["torch"])
    if states["cuda"] and th.cuda.is_available() and len(states["cuda"]) == th.cuda.device_count():
        th.cuda.set_rng_state_all(states["cuda"])
    model.action_space.np_random.bit_generator.state = states["action_space"]
    if states["exploration"] is not None:
        model.exploration_rng.bit_generator.state = states["exploration"]  # type: ignore[attr-defined]


# ---------------------------------------------------------------------------------------------------
# The callback
# ---------------------------------------------------------------------------------------------------
class EpisodeCheckpointCallback(BaseCallback):
    """Checkpoints every ``save_freq`` episodes, at the end of training and on SIGTERM or SIGINT; each one resumes exactly.

    A checkpoint is taken between rounds of updates (at the next ``on_rollout_start``), where no episode is in
    progress: the first boundary after every ``save_freq``-th episode (all envs together). Each is the
    :func:`save_checkpoint` folder ``<save_path>/<name_prefix>_<episodes>_episodes``, keeping the state of
    ``callbacks`` and of this callback; ``<save_path>/latest`` names the newest. The ``n_resumable`` newest
    keep what resuming needs; older ones keep ``model.zip`` only (a replay buffer takes about 0.2 GB per
    million transitions).

    It also keeps the run's training clock: :attr:`train_seconds` and :attr:`train_cpu_seconds` count every
    stretch of training the run had, resumed ones included (None after resuming from a checkpoint written
    before the clock was kept), and each env's episode count, :attr:`n_episodes_per_env` (what a resumed run
    keeps of each env's ``Monitor`` file).

    On SIGTERM (a scheduler's stop, ``kill``) or SIGINT (Ctrl-C) training goes on to the end of the round,
    checkpoints and stops; :attr:`stopped` is then True and :attr:`stop_signal` names the signal. A second
    SIGINT interrupts at once (``KeyboardInterrupt``), as without the callback. Resume with
    :func:`load_checkpoint` and the same callbacks, this one last.

    :param save_freq: episodes between two checkpoints (None: only at the end of training and on SIGTERM)
    :param save_path: folder of the checkpoints
    :param callbacks: the other callbacks whose state to keep (e.g. ``LearnedRewardCallback``, ``GoalEvalCallback``)
    :param name_prefix: folder name prefix
    :param n_resumable: how many of the newest checkpoints keep their replay buffer and state (None: all)
    :param handle_sigterm: checkpoint and stop on SIGTERM and SIGINT (only where training runs in the main thread)
    :param settings: the run's settings, kept in every checkpoint as ``settings.json`` (see :func:`save_checkpoint`)
    :param verbose: 1 to print each checkpoint
    """

    def __init__(
        self,
        save_freq: int | None,
        save_path: str | os.PathLike,
        callbacks: Sequence[BaseCallback] = (),
        name_prefix: str = "model",
        n_resumable: int | None = 2,
        handle_sigterm: bool = True,
        settings: Mapping[str, Any] | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if save_freq is not None and (isinstance(save_freq, bool) or not isinstance(save_freq, int) or save_freq < 1):
            raise ValueError(f"save_freq must be a positive number of episodes or None, got {save_freq!r}")
        if n_resumable is not None and n_resumable < 1:
            raise ValueError(f"n_resumable must be a positive number of checkpoints or None, got {n_resumable}")
        self.save_freq = save_freq
        self.save_path = Path(save_path)
        self.callbacks = list(callbacks)
        self.name_prefix = name_prefix
        self.n_resumable = n_resumable
        self.handle_sigterm = handle_sigterm
        self.settings = None if settings is None else dict(settings)
        self.n_episodes = 0
        self.n_episodes_per_env: list[int] = []  # sized at the first step (or by a checkpoint's state)
        self.last_checkpoint: Path | None = None
        self.stopped = False  # True once a signal's checkpoint is written
        self.stop_signal: str | None = None  # "SIGTERM" or "SIGINT", once one asked to stop
        self._due = False
        self._saved_at_timesteps: int | None = None
        self._previous_handlers: dict[int, Any] = {}
        self.clock = TrainingClock()

    def _init_callback(self) -> None:
        buffer, train_freq = self.model.replay_buffer, self.model.train_freq  # type: ignore[attr-defined]
        if not isinstance(buffer, ImagineReplayBuffer):
            raise ValueError(f"EpisodeCheckpointCallback needs an ImagineReplayBuffer, got {type(buffer).__name__}")
        if train_freq.unit == TrainFrequencyUnit.STEP and train_freq.frequency % buffer.max_episode_steps:
            raise ValueError(
                f"checkpoints are taken between rounds of updates, which must end with episodes: train_freq "
                f"({train_freq.frequency} steps per env) must be a multiple of the episode length ({buffer.max_episode_steps})"
            )
        self.save_path.mkdir(parents=True, exist_ok=True)
        _remove_stale(self.save_path, f".*{_TEMP_SUFFIX}")
        _remove_stale(self.save_path, f".{self.name_prefix}_*.zip")  # left by killed saves of the earlier one-file checkpoints

    def _on_training_start(self) -> None:
        self.clock.start()
        if self.handle_sigterm and threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGTERM, signal.SIGINT):
                # A SIGINT that the process ignores (a background job's, nohup's) stays ignored.
                if not (signum == signal.SIGINT and signal.getsignal(signum) == signal.SIG_IGN):
                    self._previous_handlers[signum] = signal.signal(signum, self._request_stop)

    def _request_stop(self, signum: int, frame: Any) -> None:
        self.stop_signal = self.stop_signal or signal.Signals(signum).name
        if signum == signal.SIGINT:
            # A second Ctrl-C is the user's "now": the handler that was there before (KeyboardInterrupt) takes it.
            signal.signal(signal.SIGINT, self._previous_handlers.get(signal.SIGINT) or signal.default_int_handler)
            if self.verbose >= 1:
                print("SIGINT: checkpointing at the end of this round, then stopping (Ctrl-C again to stop at once)")

    def _on_step(self) -> bool:
        if self.stopped:
            return False  # the first step after the signal's checkpoint: SB3 stops before storing it
        dones = self.locals["dones"]
        if not self.n_episodes_per_env:
            self.n_episodes_per_env = [0] * len(dones)
        for index in np.flatnonzero(dones):
            self.n_episodes += 1
            self.n_episodes_per_env[index] += 1
            if self.save_freq is not None and self.n_episodes % self.save_freq == 0:
                self._due = True
        return True

    def _on_rollout_start(self) -> None:
        if self._due or self.stop_signal is not None:
            self.save()
            self.stopped = self.stop_signal is not None

    def _on_training_end(self) -> None:
        for signum, handler in self._previous_handlers.items():
            if handler is not None:  # None: a handler set outside Python, which cannot be put back
                signal.signal(signum, handler)
        self._previous_handlers = {}
        # Saved already: a signal's checkpoint (training then took one more step), or a resumed run with nothing to train.
        if not self.stopped and self._saved_at_timesteps != self.num_timesteps:
            if self.model.replay_buffer.n_episodes_in_progress:  # type: ignore[attr-defined]
                warnings.warn(
                    "training stopped in the middle of a round (another callback returned False): no final "
                    f"checkpoint; the latest is {self.last_checkpoint}",
                    stacklevel=2,
                )
            else:
                self.save()
        self.stopped = self.stopped or self.stop_signal is not None
        self.clock.stop()

    def save(self) -> Path:
        """Write a checkpoint now (between rounds: see the class docstring) and point ``latest`` at it."""
        self._due = False
        self._saved_at_timesteps = self.num_timesteps
        path = self.save_path / f"{self.name_prefix}_{self.n_episodes}_episodes"
        save_checkpoint(self.model, path, [*self.callbacks, self], self.settings)  # type: ignore[arg-type]
        write_text_atomically(self.save_path / LATEST, path.name + "\n")
        self.last_checkpoint = path
        self._prune()
        if self.verbose >= 1:
            print(f"checkpoint {path}")
        return path

    def checkpoints(self) -> list[tuple[int, Path]]:
        """(episodes, folder) of the checkpoints in ``save_path``, oldest first."""
        return list_checkpoints(self.save_path, self.name_prefix)

    def _prune(self) -> None:
        """Older checkpoints than the ``n_resumable`` newest keep ``model.zip`` only."""
        if self.n_resumable is None:
            return
        for _, path in self.checkpoints()[: -self.n_resumable]:
            for name in CHECKPOINT_FILES[1:]:
                (path / name).unlink(missing_ok=True)

    @property
    def train_seconds(self) -> float | None:
        """Wall-clock seconds of training so far, over every stretch of the run."""
        return self.clock.seconds

    @property
    def train_cpu_seconds(self) -> float | None:
        """CPU seconds of this process's training so far (all its threads), over every stretch of the run."""
        return self.clock.cpu_seconds

    def state_dict(self) -> dict[str, Any]:
        """The episode counts (all envs, each env), the timesteps of the checkpoint being written and the training clock."""
        return {
            "n_episodes": self.n_episodes,
            "n_episodes_per_env": list(self.n_episodes_per_env),
            "saved_at_timesteps": self._saved_at_timesteps,
            "train_seconds": self.train_seconds,
            "train_cpu_seconds": self.train_cpu_seconds,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.n_episodes = int(state["n_episodes"])
        # Absent from checkpoints written before it was kept: sized again at the first step, unknown until then.
        self.n_episodes_per_env = [int(n) for n in state.get("n_episodes_per_env", [])]
        self._saved_at_timesteps = state["saved_at_timesteps"]
        # Absent from checkpoints written before the clock was kept: the run's earlier time is unknown.
        self.clock.resume_from(state.get("train_seconds"), state.get("train_cpu_seconds"))
