"""Training runs of examples/train_imagine.py for the tests: run one, compare what two of them learned."""

import csv
import io
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import torch as th

from sb3_imagine import removed

SCRIPT = Path(__file__).parent.parent / "examples" / "train_imagine.py"
# Catches a hang, not a slow run: alone each run takes under a minute, on a loaded 2-core machine (CI beside training
# runs) one took over 300 s.
TIMEOUT = 900


def train(out, *flags):
    command = [sys.executable, str(SCRIPT), *flags, "--output-dir", str(out)]
    return subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT)


def trained(out, *flags):
    """:func:`train`, which must succeed (its stderr's end is the failure message)."""
    result = train(out, *flags)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def policy_tensors(path):
    with zipfile.ZipFile(path) as archive:
        return th.load(io.BytesIO(archive.read("policy.pth")), weights_only=True)


def assert_same_model(path, other):
    tensors, other_tensors = policy_tensors(path), policy_tensors(other)
    assert tensors.keys() == other_tensors.keys()
    differing = [name for name, value in tensors.items() if not th.equal(value, other_tensors[name])]
    assert not differing, f"{len(differing)} of {len(tensors)} tensors differ: {differing[:5]}"


def eval_rows(out):
    with (out / "eval.csv").open() as file:
        return [{k: v for k, v in row.items() if k not in ("seconds", "cpu_seconds")} for row in csv.DictReader(file)]


def with_saved_data(path, out, change):
    """A copy of the model file at ``path`` whose saved data ``change`` edits in place (a dict, as SB3 reads it), as
    another version of the package would have saved it."""
    with zipfile.ZipFile(path) as source, zipfile.ZipFile(out, "w") as target:
        for item in source.infolist():
            content = source.read(item.filename)
            if item.filename == "data":
                data = json.loads(content)
                change(data)
                content = json.dumps(data).encode()
            target.writestr(item, content)
    return out


# Every option that left the package at the value that is its behaviour now (the n-step discount at any value).
REMOVED_AT_TODAYS_VALUES = {**removed.MODEL_ATTRIBUTES, **removed.POLICY_KWARGS, **removed.BUFFER_KWARGS, "gamma": 0.98}


def saved_with(options):
    """A change for :func:`with_saved_data`: ``options`` that left the package set in the saved data, where each was
    kept (the policy's keywords, the replay buffer's, or the model's attributes)."""

    def change(data):
        for name, value in options.items():
            if name in removed.POLICY_KWARGS:
                data["policy_kwargs"][name] = value
            elif name in removed.BUFFER_KWARGS:
                data["replay_buffer_kwargs"][name] = value
            else:
                data[name] = value

    return change
