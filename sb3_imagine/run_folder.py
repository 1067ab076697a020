"""The folder of a training run: what a run writes there, which process owns it, what a resumed run keeps of it.

``examples/train_imagine.py`` writes the files of :data:`RUN_FILES` into its ``--output-dir``;
``scripts/run_experiments.py`` and ``scripts/report.py`` read them. They meet here:

- :class:`RunLock` and :func:`lock_owner`: one live process owns a run folder (``run.lock``, with its pid and
  host); a second run, a resume or an overwrite of a live run is refused; a lock left by a crash is taken over;
  :func:`running_in` holds the lock for a script and turns what stops it into a message that says how to go on;
- :func:`prepare`: a fresh run's folder, refusing one that holds a run;
- :func:`read_json` and :func:`read_final`: ``args.json`` and ``final.json``, a torn file told from a missing one
  (:class:`RunFileError`); :func:`flat_settings` and :func:`grouped_settings`: a script's grouped ``Args`` as
  ``args.json`` keeps them, one key per flag, and back;
- resuming: :func:`resumed_args` and :func:`resumed_settings` (the run's settings, and the flags a resume may change),
  :func:`load_resumable` (the newest checkpoint that loads, past any that does not), :func:`forget_after`
  (what the run wrote after that checkpoint: later checkpoints, ``final.json``, ``model.zip``, monitor rows);
- :func:`make_logger`: SB3's logger on ``progress.csv``, cut back to the checkpoint on resume;
- :func:`ignore_stop_signals`: ``SubprocVecEnv`` workers that leave SIGTERM and Ctrl-C to the trainer.

Files appear whole or are cut back: JSON files are written with :func:`write_text_atomically` and checkpoints
with :func:`save_checkpoint`; the CSV files (``progress.csv``, ``eval.csv``, ``monitor/*.monitor.csv``) gain
one row at a time, and a resumed run cuts each back to its checkpoint, a torn last row included.
"""

from __future__ import annotations

import csv
import dataclasses
import errno
import fcntl
import io
import json
import math
import os
import shutil
import signal
import socket
import time
import warnings
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

import gymnasium as gym
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import CSVOutputFormat, KVWriter, Logger, filter_excluded_keys, make_output_format
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.utils import get_latest_run_id
from stable_baselines3.common.vec_env import VecEnv

from sb3_imagine import removed
from sb3_imagine.checkpoint import (
    CHECKPOINT_FILES,
    LATEST,
    SETTINGS_FILE,
    CorruptCheckpointError,
    EpisodeCheckpointCallback,
    is_complete,
    list_checkpoints,
    load_checkpoint,
    write_text_atomically,
)

# What a run writes into its folder (run_experiments.py adds train.log beside them); run.lock while it runs.
RUN_FILES = ("args.json", "progress.csv", "eval.csv", "final.json", "model.zip", "checkpoints", "monitor")
LOCK_FILE = "run.lock"
_TIMESTEPS_KEY = "time/total_timesteps"  # progress.csv's column of env steps, as SB3's logger names it
_LOCK_TRIES = 20  # a lock held for an instant (lock_owner's look) is tried again, 50 ms apart
_LOCK_RETRY_SECONDS = 0.05
SettingsT = TypeVar("SettingsT")


class RunFolderError(Exception):
    """The run folder cannot be used as asked; the message says why and what to do."""


class RunFileError(RunFolderError):
    """A run file that exists but does not read: torn (a crash, a full disk) or garbled."""


# ---------------------------------------------------------------------------------------------------
# Who owns the folder
# ---------------------------------------------------------------------------------------------------
class Owner(NamedTuple):
    """The process that holds a run folder's lock (None where the lock file does not say)."""

    pid: int | None
    host: str | None

    def __str__(self) -> str:
        return "another process" if self.pid is None else f"pid {self.pid} on {self.host}"


def _read_owner(descriptor: int) -> Owner | None:
    try:
        data = json.loads(os.pread(descriptor, 4096, 0))
        return Owner(int(data["pid"]), str(data["host"]))
    except (ValueError, KeyError, TypeError):
        return None  # empty: a lock being written, or released


class RunLock:
    """Exclusive ownership of a run folder for as long as a process holds it: an ``flock`` on ``<folder>/run.lock``.

    The kernel releases an ``flock`` when its process ends, however it ends, so a crash (or ``kill -9``) never leaves
    a folder locked: the next owner takes the lock over, and the pid and host that the file still names tell it
    whose it was. A released lock's file is removed.

    :param folder: the run folder (created if missing)
    """

    def __init__(self, folder: str | os.PathLike) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_FILE
        self._descriptor: int | None = None

    def acquire(self) -> Owner | None:
        """Own the folder.

        :return: the owner whose lock a crash left (taken over, with a warning), or None
        :raises RunFolderError: if a live process owns the folder, or the folder is a file or cannot be written
        """
        with self._writable():
            self.folder.mkdir(parents=True, exist_ok=True)
        for _ in range(_LOCK_TRIES):
            with self._writable():
                descriptor = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(descriptor)
                time.sleep(_LOCK_RETRY_SECONDS)
                continue
            except OSError as error:  # a file system without locks (some network ones)
                os.close(descriptor)
                warnings.warn(f"cannot lock {self.path} ({error}): a second run into {self.folder} would not be refused")
                return None
            if not _same_file(descriptor, self.path):  # released and removed by its owner since it was opened
                os.close(descriptor)
                continue
            stale = _read_owner(descriptor)
            os.ftruncate(descriptor, 0)
            os.pwrite(descriptor, json.dumps({"pid": os.getpid(), "host": socket.gethostname()}).encode(), 0)
            os.fsync(descriptor)
            self._descriptor = descriptor
            if stale is not None:
                warnings.warn(f"took over {self.path} from {stale}, which is no longer running (it crashed or was killed)")
            return stale
        raise RunFolderError(
            f"{self.folder} is in use by a run still going ({lock_owner(self.folder) or Owner(None, None)}, "
            f"{self.path}): wait for it to end, or stop it (SIGTERM or Ctrl-C checkpoints it) and then --resume"
        )

    @contextmanager
    def _writable(self) -> Iterator[None]:
        """Turn the errors of a folder that is a file, or that this process cannot write to, into what to do."""
        try:
            yield
        except (FileExistsError, NotADirectoryError):
            file = next(path for path in (self.folder, *self.folder.parents) if path.exists() and not path.is_dir())
            raise RunFolderError(
                f"{self.folder} cannot be a run folder: {file} is a file; choose another --output-dir"
            ) from None
        except OSError as error:
            if error.errno not in (errno.EACCES, errno.EPERM, errno.EROFS):
                raise
            raise RunFolderError(
                f"{self.folder} cannot be a run folder: {error.filename} cannot be written ({error.strerror}); "
                "choose an --output-dir that can be"
            ) from None

    def release(self) -> None:
        """Give the folder up; the lock file is removed."""
        if self._descriptor is None:
            return
        try:
            if _same_file(self._descriptor, self.path):
                self.path.unlink()
        finally:
            os.close(self._descriptor)
            self._descriptor = None

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.release()


@contextmanager
def running_in(folder: Path) -> Iterator[None]:
    """Hold ``folder``'s :class:`RunLock` while a training script runs; end the script with a message saying how to go on
    when the folder is refused, Ctrl-C interrupts it or the disk is full (``SystemExit``)."""
    try:
        with RunLock(folder):
            yield
    except RunFolderError as error:
        raise SystemExit(str(error)) from None
    except KeyboardInterrupt:
        raise SystemExit(f"interrupted: continue with --output-dir {folder} --resume") from None
    except OSError as error:
        if error.errno not in (errno.ENOSPC, errno.EDQUOT):
            raise
        raise SystemExit(f"{error}: free some space, then continue with --output-dir {folder} --resume") from None


def _same_file(descriptor: int, path: Path) -> bool:
    try:
        return os.stat(path).st_ino == os.fstat(descriptor).st_ino
    except FileNotFoundError:
        return False


def lock_owner(folder: str | os.PathLike) -> Owner | None:
    """The live process that owns a run folder (:class:`RunLock`), or None if none does.

    It looks without waiting, with a shared lock held for an instant (an owner's exclusive one excludes it).
    """
    path = Path(folder) / LOCK_FILE
    try:
        descriptor = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return None
    try:
        fcntl.flock(descriptor, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _read_owner(descriptor) or Owner(None, None)
    except OSError:  # no locks on this file system: nobody can be known to own it
        return None
    finally:
        os.close(descriptor)
    return None


# ---------------------------------------------------------------------------------------------------
# A fresh run's folder, and the files it leaves
# ---------------------------------------------------------------------------------------------------
def prepare(folder: Path, overwrite: bool) -> None:
    """Make ``folder`` ready for a fresh run: refuse one that holds another run's files unless ``overwrite`` (then
    delete them). Without the check a second run would append to the first one's eval.csv and replace its other files.
    """
    existing = [name for name in RUN_FILES if (folder / name).exists()]
    if existing and not overwrite:
        raise RunFolderError(
            f"{folder} already holds a run ({', '.join(existing)}): pass --resume to continue it, --overwrite to "
            "replace it, or choose another --output-dir"
        )
    for name in existing:
        path = folder / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
    folder.mkdir(parents=True, exist_ok=True)


def read_json(path: Path) -> dict[str, Any]:
    """A run's JSON file (``args.json``, ``final.json``).

    :raises FileNotFoundError: if there is none
    :raises RunFileError: if it is torn or garbled, naming it
    """
    data = path.read_bytes()
    try:
        value = json.loads(data)
    except ValueError as error:  # JSONDecodeError, UnicodeDecodeError
        raise RunFileError(f"{path} is torn or garbled ({'empty' if not data.strip() else error})") from None
    if not isinstance(value, dict):
        raise RunFileError(f"{path} is garbled (a JSON {type(value).__name__}, not an object)")
    return value


def write_json(path: Path, value: Mapping[str, Any]) -> None:
    """Write a run's JSON file whole or not at all (a full disk leaves the old file, or none)."""
    write_text_atomically(path, json.dumps(value, default=str, indent=2))


def read_final(folder: Path) -> dict[str, Any] | None:
    """A run's results (``final.json``), None while it has none: a finished run is one this returns.

    :raises RunFileError: if ``final.json`` is torn or garbled (the run is not finished: ``--resume`` evaluates again)
    """
    try:
        return read_json(folder / "final.json")
    except FileNotFoundError:
        return None


# ---------------------------------------------------------------------------------------------------
# Resuming
# ---------------------------------------------------------------------------------------------------
def flat_settings(args: Any) -> dict[str, Any]:
    """A script's ``Args`` dataclass as ``args.json`` keeps it, as JSON: one key per flag, the fields of its nested groups
    (tyro's ``OmitArgPrefixes``) at the top, so that the file's keys stay those of the flags whatever the grouping."""
    flat: dict[str, Any] = {}
    for field in dataclasses.fields(args):
        value = getattr(args, field.name)
        flat.update(flat_settings(value) if dataclasses.is_dataclass(value) else {field.name: value})
    return json.loads(json.dumps(flat, default=str))


def grouped_settings(cls: type[SettingsT], settings: Mapping[str, Any]) -> SettingsT:
    """The ``Args`` of :func:`flat_settings`' keys: each value to the field of its name, in ``cls`` or in the group
    (a dataclass field's ``default_factory``) that holds it; a missing one keeps its default."""
    values: dict[str, Any] = {}
    for field in dataclasses.fields(cls):  # type: ignore[arg-type]
        group = field.default_factory
        if isinstance(group, type) and dataclasses.is_dataclass(group):
            values[field.name] = grouped_settings(group, settings)
        elif field.name in settings:
            values[field.name] = settings[field.name]
    return cls(**values)


def fields_on_command_line(argv: Sequence[str], names: Collection[str]) -> set[str]:
    """The fields among ``names`` that a tyro command line sets (``--n-envs 2``, ``--n_envs=2``,
    ``--no-progress-bar``), whatever their values: a flag typed with its default value is given all the same."""
    given = set()
    for word in argv:
        if not word.startswith("--"):
            continue
        name = word[2:].split("=", 1)[0].replace("-", "_")
        if name in names:
            given.add(name)
        elif name.startswith("no_") and name[3:] in names:
            given.add(name[3:])
    return given


def saved_settings(folder: Path, checkpoints: Path) -> dict[str, Any]:
    """The settings of the run in ``folder``: its ``args.json``, else the newest checkpoint's ``settings.json``.

    :raises RunFolderError: if neither reads
    """
    path = folder / "args.json"
    try:
        return read_json(path)
    except FileNotFoundError:
        problem = f"{folder} holds no run to resume (no args.json)"
    except RunFileError as error:
        problem = str(error)
    for _, checkpoint in reversed(list_checkpoints(checkpoints)):
        try:
            settings = read_json(checkpoint / SETTINGS_FILE)
        except (FileNotFoundError, RunFileError):
            continue
        warnings.warn(f"{problem}: the run's settings are read from {checkpoint / SETTINGS_FILE}")
        return settings
    if (folder / "args.json").exists():
        problem += (
            ", and no checkpoint keeps the run's settings: write args.json again with the run's flags, or start "
            "afresh in another --output-dir"
        )
    raise RunFolderError(problem)


def resumed_settings(
    saved: Mapping[str, Any],
    asked: Mapping[str, Any],
    defaults: Mapping[str, Any],
    given: Collection[str],
    overrides: Sequence[str],
    removed_settings: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The settings of a resumed run: the run's (``saved``), with those of ``overrides`` that the command line gives.

    Any other setting the command line gives must agree with the run's, whatever its value (a default one included):
    a resumed run is the same run. A saved setting that the script no longer has is dropped where it holds the value
    of ``removed_settings`` (what the script does now), and refused otherwise: the run would not go on as it began.

    :param saved: the run's settings (its args.json), as JSON
    :param asked: the settings of the resuming command line, as JSON
    :param defaults: every setting's default, as JSON
    :param given: the settings the command line gives (:func:`fields_on_command_line`)
    :param overrides: the settings a resumed run may change
    :param removed_settings: settings the script no longer has, with the value that is its behaviour now
        (``sb3_imagine.removed.SETTINGS`` for ``train_imagine.py``)
    :raises RunFolderError: naming the settings that differ
    """
    gone = removed.differing(saved, removed_settings or {})
    if gone:
        flags = ", ".join(f"--{name.replace('_', '-')} {value}" for name, value in gone.items())
        raise RunFolderError(
            f"the run was made with {flags}, which left sb3_imagine: resume it with the package at commit "
            f"{removed.COMMIT}, which has them (docs/defaults.md)"
        )
    run = {**defaults, **{name: value for name, value in saved.items() if name in defaults}}
    conflicts = [
        f"--{name.replace('_', '-')} {asked[name]} (the run's: {run[name]})"
        for name in asked
        if name in given and name not in overrides and asked[name] != run[name]
    ]
    if conflicts:
        raise RunFolderError(
            f"a resumed run keeps its settings (args.json); these differ: {', '.join(conflicts)}. Only "
            f"{', '.join('--' + name.replace('_', '-') for name in overrides)} may change"
        )
    return {**run, **{name: asked[name] for name in overrides if name in given}}


def resumed_args(
    args: SettingsT,
    given: Collection[str] | None,
    overrides: Sequence[str],
    removed_settings: Mapping[str, Any] | None = None,
    as_flags_now: Callable[[Mapping[str, Any]], dict[str, Any]] | None = None,
) -> SettingsT:
    """A script's ``Args`` for ``--resume``: the settings of the run in its ``output_dir`` (:func:`saved_settings`), with
    those of ``overrides`` that the command line gives (:func:`resumed_settings`).

    :param args: the resuming command line's ``Args`` (a dataclass with ``output_dir``, ``resume`` and ``overwrite``
        among its fields or its groups' fields; its class builds the defaults)
    :param given: the flags the command line gives (None: those unlike the defaults)
    :param overrides: the settings a resumed run may change
    :param removed_settings: settings the script no longer has, with the value that is its behaviour now
    :param as_flags_now: turns a run's saved settings into the script's flags of today, where flags were folded into
        others (``sb3_imagine.run_settings.as_flags_now`` for ``train_imagine.py``)
    """
    asked, defaults = flat_settings(args), flat_settings(type(args)())
    if given is None:
        given = {name for name in asked if asked[name] != defaults[name]}
    folder = Path(asked["output_dir"])
    saved = saved_settings(folder, folder / "checkpoints")
    if as_flags_now is not None:
        saved = as_flags_now(saved)
    merged = resumed_settings(saved, asked, defaults, set(given) - {"output_dir", "resume"}, overrides, removed_settings)
    merged.update(output_dir=folder, resume=True, overwrite=False)
    return grouped_settings(type(args), merged)


def load_resumable(
    checkpoints: EpisodeCheckpointCallback,
    env: VecEnv,
    callbacks: Sequence[BaseCallback],
    device: str = "auto",
    fallback: bool = True,
) -> tuple[OffPolicyAlgorithm, Path]:
    """The model of the newest complete checkpoint that loads (:func:`load_checkpoint`), and that checkpoint, which
    ``<save_path>/latest`` is pointed at.

    Each newer one that does not load, or lacks one of its files, is reported by file and reason, and moved aside to
    ``<name>.unloadable-<n>`` (kept for inspection; the resumed run writes it again). Older checkpoints than the
    newest complete one keep ``model.zip`` only (:class:`EpisodeCheckpointCallback` prunes them).

    :param checkpoints: the run's checkpoint callback (its folder and name prefix), last of ``callbacks``
    :param env: the run's envs
    :param callbacks: the run's callbacks holding training state, as :func:`load_checkpoint` takes them
    :param device: torch device of the model
    :param fallback: go back past a checkpoint that does not load (False: refuse it)
    :raises RunFolderError: if no complete checkpoint loads (or, without ``fallback``, the newest does not)
    """
    found = [path for _, path in reversed(list_checkpoints(checkpoints.save_path, checkpoints.name_prefix))]
    complete = [path for path in found if is_complete(path)]
    n_newer = found.index(complete[0]) if complete else 0  # incomplete, yet newer than every complete one: lost files
    failures = [_lacking(path) for path in found[:n_newer]]
    for path in complete:
        if failures and not fallback:
            break
        try:
            model = load_checkpoint(path, env, callbacks, device=device)
        except CorruptCheckpointError as error:
            failures.append(error)
            continue
        for failure in failures:
            aside = _move_aside(failure.file.parent, "unloadable")
            warnings.warn(f"{failure}: moved aside to {aside.name}; resuming from {path.name}, an older checkpoint")
        write_text_atomically(checkpoints.save_path / LATEST, path.name + "\n")
        return model, path
    if failures and not fallback:
        raise RunFolderError(
            f"checkpoint {failures[0].file.parent.name} does not load: {failures[0]}; without --strict-resume the run "
            "resumes from the newest checkpoint that loads"
        )
    reasons = "; ".join(str(failure) for failure in failures)
    partial = len(found) - len(complete) - n_newer
    raise RunFolderError(
        f"{checkpoints.save_path} holds no checkpoint to resume from"
        + (f": {reasons}" if reasons else " (a run writes one every --checkpoint-freq episodes, at its end and on SIGTERM)")
        + (f"; {partial} older ones keep model.zip only" if partial else "")
        + ": start the run afresh in another --output-dir, or here with --overwrite (which deletes this one)"
    )


def _lacking(path: Path) -> CorruptCheckpointError:
    """The error of a checkpoint folder that lacks some of :data:`CHECKPOINT_FILES`, naming the first one it lacks."""
    missing = [name for name in CHECKPOINT_FILES if not (path / name).is_file()]
    rest = missing[1:]
    also = f", as {'is' if len(rest) == 1 else 'are'} {' and '.join(rest)}" if rest else ""
    return CorruptCheckpointError(path / missing[0], f"it is missing{also}")


def _move_aside(path: Path, why: str) -> Path:
    n = 1
    while path.with_name(f"{path.name}.{why}-{n}").exists():
        n += 1
    aside = path.with_name(f"{path.name}.{why}-{n}")
    os.replace(path, aside)
    return aside


def forget_after(folder: Path, checkpoints: EpisodeCheckpointCallback, env: VecEnv) -> None:
    """Delete what the run in ``folder`` wrote after the checkpoint that ``checkpoints`` was just loaded from, which
    the resumed run writes again: later checkpoints, ``final.json``, ``model.zip``, and each env's ``Monitor`` rows
    past the checkpoint's episodes (eval.csv and progress.csv are cut back by the evaluation callback and the logger).

    :param folder: the run folder
    :param checkpoints: the run's checkpoint callback, as the checkpoint left it
    :param env: the run's envs, built with ``Monitor(override_existing=False)`` in ``folder / "monitor"``
    """
    (folder / "final.json").unlink(missing_ok=True)
    (folder / "model.zip").unlink(missing_ok=True)
    for episodes, path in checkpoints.checkpoints():
        if episodes > checkpoints.n_episodes:
            shutil.rmtree(path)
    per_env = checkpoints.n_episodes_per_env
    if not per_env and checkpoints.n_episodes % env.num_envs == 0:
        # A checkpoint written before the per-env counts were kept: the envs play their episodes in step.
        per_env = checkpoints.n_episodes_per_env = [checkpoints.n_episodes // env.num_envs] * env.num_envs
    if len(per_env) != env.num_envs:
        warnings.warn(f"the checkpoint does not say how many episodes each env played: {folder / 'monitor'} is kept whole")
        return
    for index, n_episodes in enumerate(per_env):
        t_start = _cut_monitor(folder / "monitor" / f"{index}.monitor.csv", n_episodes)
        # The episodes' times ("t") go on from the run's start, not from the resume's.
        env.set_attr("t_start", t_start, indices=[index])


def _cut_monitor(path: Path, n_episodes: int) -> float:
    """Cut a ``Monitor`` file back to its first ``n_episodes`` rows, in place (the env appends to it); its t_start.
    A file without its header (lost) gets one, starting now."""
    data = path.read_bytes() if path.exists() else b""
    lines = data.splitlines(keepends=True)
    if len(lines) < 2 or not lines[0].startswith(b"#") or not lines[1].endswith(b"\n"):
        t_start = time.time()
        warnings.warn(f"{path} has lost its header: it starts again, without the {n_episodes} episodes before the checkpoint")
        path.write_text("#" + json.dumps({"t_start": t_start}) + "\nr,l,t\n")
        return t_start
    rows = [line for line in lines[2:] if line.endswith(b"\n")]  # a torn last row is dropped
    if len(rows) < n_episodes:
        warnings.warn(f"{path} holds {len(rows)} episodes, its checkpoint {n_episodes}: it goes on from there")
    os.truncate(path, len(lines[0]) + len(lines[1]) + sum(len(row) for row in rows[:n_episodes]))
    return float(json.loads(lines[0][1:])["t_start"])


# ---------------------------------------------------------------------------------------------------
# progress.csv
# ---------------------------------------------------------------------------------------------------
class RunCSVOutputFormat(CSVOutputFormat):
    """SB3's CSV log, whose rows are only ever appended whole: a file that stops mid-row has lost that row only.

    SB3's own format rewrites the file in place when a new column appears (a crash then tears every row).
    This one rewrites it with :func:`write_text_atomically`, then appends. Every row carries its env steps in
    ``time/total_timesteps``: a dump that does not record them (an evaluation's ``logger.dump(step)``, between SB3's
    own rows) gets the step it was dumped at. Continuing a file (``max_timesteps``), it keeps the rows up to the
    checkpoint and drops later ones, which the resumed run writes again.

    :param filename: the CSV file (e.g. ``progress.csv``), which may not exist yet
    :param max_timesteps: continue the file, keeping its rows whose ``time/total_timesteps`` is at most this
        (None: start it afresh)
    """

    def __init__(self, filename: str | os.PathLike, max_timesteps: int | None = None) -> None:
        self.path = Path(filename)
        keys: list[str] = []
        rows: list[list[str]] = []
        if max_timesteps is not None and self.path.exists():
            keys, rows = _read_csv_rows(self.path)
            if _TIMESTEPS_KEY in keys:
                column = keys.index(_TIMESTEPS_KEY)
                rows = [row for row in rows if _number(row[column]) <= max_timesteps]
        write_text_atomically(self.path, _csv_text(keys, rows))
        self.file = self.path.open("a")
        self.keys = keys
        self.separator = ","
        self.quotechar = '"'

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, tuple[str, ...]], step: int = 0) -> None:
        if _TIMESTEPS_KEY not in key_values:
            key_values = {**key_values, _TIMESTEPS_KEY: step}
        extra_keys = sorted(filter_excluded_keys(key_values, key_excluded, "csv").keys() - set(self.keys))
        if extra_keys:
            self.file.flush()
            _, rows = _read_csv_rows(self.path)
            keys = self.keys + extra_keys
            write_text_atomically(self.path, _csv_text(keys, [row + [""] * len(extra_keys) for row in rows]))
            self.file.close()
            self.file, self.keys = self.path.open("a"), keys
        super().write(key_values, key_excluded, step)


def _read_csv_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    """The header and the rows of a CSV file that its writer appends to; a torn last row (or one of another width) is
    left out."""
    lines = [line for line in path.read_text().splitlines(keepends=True) if line.endswith("\n")]
    table = list(csv.reader(lines))
    if not table:
        return [], []
    header = table[0]
    return header, [row for row in table[1:] if len(row) == len(header)]


def _csv_text(keys: list[str], rows: list[list[str]]) -> str:
    if not keys:
        return ""
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(keys)
    writer.writerows(rows)
    return text.getvalue()


def _number(value: str) -> float:
    try:
        return float(value)
    except ValueError:
        return math.inf  # unreadable: not kept


def ignore_stop_signals(env: gym.Env) -> gym.Env:
    """A ``SubprocVecEnv`` wrapper (``make_vec_env(wrapper_class=...)``), run in each worker as it builds its env: a
    SIGTERM or SIGINT to the process group (Ctrl-C in a terminal) leaves the worker be, so that the trainer can
    checkpoint, then close it."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return env


def make_logger(folder: Path, tensorboard_log: Path | None = None, continue_from: int | None = None) -> Logger:
    """SB3's logger: ``progress.csv`` in the run's folder (:class:`RunCSVOutputFormat`), and tensorboard events in
    ``DIR/ImagineDDPG_<n>`` (the next free n, as ``tensorboard_log=`` does in SB3) when ``tensorboard_log`` is given.

    :param folder: the run folder
    :param tensorboard_log: tensorboard's folder, or None
    :param continue_from: a resumed run's env steps: progress.csv keeps its rows up to them and goes on
    """
    formats: list[KVWriter] = [RunCSVOutputFormat(folder / "progress.csv", continue_from)]
    if tensorboard_log is not None:
        run_id = get_latest_run_id(str(tensorboard_log), "ImagineDDPG") + 1
        formats.append(make_output_format("tensorboard", str(tensorboard_log / f"ImagineDDPG_{run_id}")))
    return Logger(None, formats)
