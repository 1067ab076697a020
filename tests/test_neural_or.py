"""The neural OR: the shipped weights, their properties, and the recipe that reproduces them."""

import subprocess
import sys

import pytest
import torch as th
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_imagine.reward.neural_or import NEURAL_OR_PATH, NeuralOR, neural_or_accuracy, pretrained_neural_or, train_neural_or


def test_pretrained_or_is_accurate_and_frozen() -> None:
    or_net = pretrained_neural_or()
    assert neural_or_accuracy(or_net, n_samples=100_000, seed=1) >= 0.97
    assert all(not param.requires_grad for param in or_net.parameters())
    values = th.rand(64, 3, requires_grad=True)
    out = or_net(values)
    assert th.all((out >= 0.01) & (out <= 0.99))
    out.sum().backward()
    assert values.grad is not None and values.grad.abs().sum() > 0, "gradients flow to the object scores"
    assert all(param.grad is None for param in or_net.parameters())


@settings(max_examples=20, deadline=None)
@given(order=st.permutations(range(3)), seed=st.integers(0, 2**16))
def test_pretrained_or_is_symmetric(order: list[int], seed: int) -> None:
    or_net = pretrained_neural_or()
    values = th.rand(256, 3, generator=th.Generator().manual_seed(seed))
    th.testing.assert_close(or_net(values[:, list(order)]), or_net(values), rtol=0, atol=0)


@pytest.mark.parametrize(
    ("values", "expected"),
    [([0.0, 0.0, 0.0], False), ([0.1, 0.3, 0.2], False), ([0.9, 0.0, 0.0], True), ([0.0, 0.2, 1.0], True), ([1.0] * 3, True)],
    ids=["all-zero", "all-low", "first-high", "last-high", "all-high"],
)
def test_pretrained_or_computes_or(values: list[float], expected: bool) -> None:
    assert (pretrained_neural_or()(th.tensor(values)) > 0.5).item() == expected


def test_pretrained_or_loads_from_any_directory(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    th.testing.assert_close(pretrained_neural_or()(th.eye(3)), pretrained_neural_or()(th.eye(3)))


def test_loading_the_or_leaves_the_global_generator_alone() -> None:
    th.manual_seed(3)
    expected = th.rand(4)
    th.manual_seed(3)
    pretrained_neural_or()
    th.testing.assert_close(th.rand(4), expected)


def test_train_neural_or_is_deterministic_and_frozen() -> None:
    first = train_neural_or(seed=5, n_samples=4_000, n_epochs=2)
    second = train_neural_or(seed=5, n_samples=4_000, n_epochs=2)
    assert isinstance(first, NeuralOR) and not any(p.requires_grad for p in first.parameters())
    for a, b in zip(first.state_dict().values(), second.state_dict().values(), strict=True):
        th.testing.assert_close(a, b, rtol=0, atol=0)


@pytest.mark.slow
def test_train_neural_or_reproduces_the_shipped_network() -> None:
    or_net = train_neural_or(seed=0)
    assert neural_or_accuracy(or_net, n_samples=100_000, seed=1) >= 0.97
    points = th.rand(100_000, 3, generator=th.Generator().manual_seed(2))
    with th.no_grad():
        agreement = ((or_net(points) > 0.5) == (pretrained_neural_or()(points) > 0.5)).float().mean().item()
    assert agreement >= 0.995


def test_the_weights_ship_with_the_package_and_the_module_regenerates_them() -> None:
    assert NEURAL_OR_PATH.is_file() and NEURAL_OR_PATH.parent.name == "data"
    result = subprocess.run([sys.executable, "-m", "sb3_imagine.reward.neural_or", "--help"], capture_output=True, text=True)
    assert result.returncode == 0 and "--seed" in result.stdout and "--output" in result.stdout
