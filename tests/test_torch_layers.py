import math

import pytest
import torch as th
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from playground_env.objects import BODY_FEATURES, N_OBJECTS, OBJECT_FEATURES, OBJECT_INPUT_FEATURES, OBS_FEATURES, object_slice
from sb3_imagine.torch_layers import GatedDeepSet, GatedFlat, GoalGate, split_objects

# (object_dim, encoder_arch, output_dim, squash_output) of the paper, Supp. Section 11.2
ACTOR = (OBJECT_INPUT_FEATURES, (256, 252), 3, True)
CRITIC = (OBJECT_INPUT_FEATURES + 3, (256, 261), 1, False)


def deep_set(arch: tuple[int, tuple[int, int], int, bool], seed: int = 0) -> GatedDeepSet:
    th.manual_seed(seed)
    object_dim, encoder_arch, output_dim, squash = arch
    return GatedDeepSet(100, object_dim, encoder_arch, [256], output_dim, squash)


# ---------------------------------------------------------------------------------------------------
# Object slots
# ---------------------------------------------------------------------------------------------------
def test_split_objects_gives_body_delta_body_object_delta_object() -> None:
    state = th.arange(2 * OBS_FEATURES, dtype=th.float32)
    slots = split_objects(state[None])
    assert slots.shape == (1, N_OBJECTS, OBJECT_INPUT_FEATURES)
    body, delta = state[:OBS_FEATURES], state[OBS_FEATURES:]
    for i in range(N_OBJECTS):
        expected = th.cat([body[:BODY_FEATURES], delta[:BODY_FEATURES], body[object_slice(i)], delta[object_slice(i)]])
        th.testing.assert_close(slots[0, i], expected)
    # Hand-checked corners: object 1 starts with its type one-hot at 3 + 39 and its change at 120 + 3 + 39.
    assert slots[0, 1, 6].item() == BODY_FEATURES + OBJECT_FEATURES
    assert slots[0, 1, 6 + OBJECT_FEATURES].item() == OBS_FEATURES + BODY_FEATURES + OBJECT_FEATURES
    assert slots[0, 2, -1].item() == 2 * OBS_FEATURES - 1


def test_split_objects_keeps_leading_dimensions() -> None:
    states = th.randn(5, 7, 2 * OBS_FEATURES)
    th.testing.assert_close(split_objects(states)[3, 2], split_objects(states[3])[2])


@pytest.mark.parametrize(("state_dim", "n_objects"), [(239, 3), (240, 7), (6, 3)], ids=["odd", "uneven-objects", "no-objects"])
def test_split_objects_rejects_sizes_that_do_not_split(state_dim: int, n_objects: int) -> None:
    with pytest.raises(ValueError, match="cannot be split"):
        split_objects(th.zeros(2, state_dim), n_objects=n_objects)


# ---------------------------------------------------------------------------------------------------
# Gated deep set and flat nets
# ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("arch", [ACTOR, CRITIC], ids=["actor", "critic"])
def test_deep_set_shapes_and_squash(arch: tuple[int, tuple[int, int], int, bool]) -> None:
    net = deep_set(arch)
    objects, goal = 10 * th.randn(16, N_OBJECTS, arch[0]), th.randn(16, 100)
    out = net(objects, goal)
    assert out.shape == (16, arch[2])
    assert bool(th.all(out.abs() <= 1)) == arch[3]


@settings(max_examples=25, deadline=None)
@given(order=st.integers(1, 5).flatmap(lambda n: st.permutations(range(n))), seed=st.integers(0, 2**16))
def test_deep_set_is_invariant_to_the_order_of_objects(order: list[int], seed: int) -> None:
    generator = th.Generator().manual_seed(seed)
    net = deep_set(CRITIC, seed=seed % 7)
    objects = th.randn(4, len(order), CRITIC[0], generator=generator)
    goal = th.randn(4, 100, generator=generator)
    permuted = objects[:, list(order)]
    th.testing.assert_close(net(permuted, goal), net(objects, goal), rtol=1e-5, atol=1e-5)


def close_gate(gate: GoalGate, feature: int) -> None:
    with th.no_grad():
        gate.linear.weight[feature] = 0.0
        gate.linear.bias[feature] = -1e4  # sigmoid(-1e4) == 0 in float32


def test_a_closed_gate_hides_its_feature_from_the_deep_set() -> None:
    net = deep_set(ACTOR)
    objects, goal = th.randn(8, N_OBJECTS, ACTOR[0]), th.randn(8, 100)
    changed = objects.clone()
    changed[:, :, 10] += 5.0
    assert not th.allclose(net(changed, goal), net(objects, goal)), "an open gate lets the feature through"
    close_gate(net.gate, 10)
    th.testing.assert_close(net(changed, goal), net(objects, goal), rtol=0, atol=0)


@pytest.mark.parametrize(("input_dim", "output_dim", "squash"), [(240, 3, True), (243, 1, False)], ids=["actor", "critic"])
def test_flat_net_shapes_and_gate(input_dim: int, output_dim: int, squash: bool) -> None:
    th.manual_seed(0)
    net = GatedFlat(100, input_dim, [256, 256], output_dim, squash)
    inputs, goal = 10 * th.randn(8, input_dim), th.randn(8, 100)
    out = net(inputs, goal)
    assert out.shape == (8, output_dim)
    assert bool(th.all(out.abs() <= 1)) == squash
    changed = inputs.clone()
    changed[:, 0] += 5.0
    assert not th.allclose(net(changed, goal), out)
    close_gate(net.gate, 0)
    th.testing.assert_close(net(changed, goal), net(inputs, goal), rtol=0, atol=0)


def test_linear_layers_are_he_uniform_with_zero_biases() -> None:
    net = deep_set(CRITIC)
    layers = [m for m in net.modules() if isinstance(m, nn.Linear)]
    assert len(layers) == 5  # gate, 2 encoder layers, 2 head layers
    for layer in layers:
        bound = math.sqrt(6 / layer.in_features)
        assert layer.weight.abs().max() <= bound
        assert layer.weight.std().item() == pytest.approx(math.sqrt(2 / layer.in_features), rel=0.1)
        assert th.all(layer.bias == 0)


def test_gated_nets_reject_mismatched_inputs() -> None:
    net = deep_set(ACTOR)
    with pytest.raises(ValueError, match="expected objects"):
        net(th.zeros(4, N_OBJECTS, 87), th.zeros(4, 100))
    with pytest.raises(ValueError, match="same batch"):
        net(th.zeros(4, N_OBJECTS, 84), th.zeros(5, 100))
    with pytest.raises(ValueError, match="at least one layer"):
        GatedDeepSet(100, 84, [], [256], 3)
