"""The replay buffer's decision cache: columns per goal, bits per state, rescored only where stale."""

import pickle

import numpy as np
import pytest
import torch as th

from sb3_imagine.decision_cache import COLUMN_BLOCK, DecisionCache, column_bits, pack_bits

N_SLOTS, N_ROWS = 4, 3


def goal(i):
    return (i, 0, 0, 0)


def scorer(calls):
    """Goal (i, ...) holds at step s of slot k when (i + k + s) is even; ``calls`` records the (slots, goals) scored."""

    def score(slots, goal_ids):
        calls.append((slots.tolist(), goal_ids[:, 0].tolist()))
        steps = np.tile(np.arange(N_ROWS), len(slots))
        rows = np.repeat(slots, N_ROWS) + steps
        return th.as_tensor((rows[:, None] + goal_ids[None, :, 0]) % 2 == 0)

    return score


def truth(slots, steps, goals):
    return (np.asarray(slots)[:, None] + np.asarray(steps)[:, None] + np.asarray(goals)[None, :]) % 2 == 0


def test_bits_pack_eight_columns_a_byte_and_read_back():
    bits = th.rand(5, 19) < 0.5
    packed = pack_bits(bits)
    assert packed.shape == (5, 3) and packed.dtype == th.uint8
    assert th.equal(column_bits(packed, th.arange(19)), bits)
    assert th.equal(column_bits(packed, th.tensor([18, 3])), bits[:, [18, 3]])


def test_goals_get_columns_in_order_and_the_cache_starts_over_when_old_ones_pile_up():
    cache = DecisionCache(N_SLOTS, N_ROWS, 4, th.device("cpu"))
    np.testing.assert_array_equal(cache.columns_of([goal(5), goal(7), goal(5)]), [0, 1, 0])
    np.testing.assert_array_equal(cache.columns_of([goal(7), goal(9)]), [1, 2])
    assert cache.n_columns_allocated == COLUMN_BLOCK and cache.bits.shape == (N_SLOTS, N_ROWS, COLUMN_BLOCK // 8)
    # Full with goals no longer asked for: one more goal starts the cache over.
    np.testing.assert_array_equal(cache.columns_of([goal(100 + i) for i in range(125)]), range(3, 128))
    assert cache.n_columns_allocated == 2 * COLUMN_BLOCK
    np.testing.assert_array_equal(cache.columns_of([goal(999), goal(5)]), [0, 1])
    assert cache.column_goals == [goal(999), goal(5)] and cache.n_columns_allocated == COLUMN_BLOCK


def test_only_stale_slots_and_new_columns_are_scored_and_the_bits_are_the_scorer_s():
    cache, calls = DecisionCache(N_SLOTS, N_ROWS, 4, th.device("cpu")), []
    columns = th.as_tensor(cache.columns_of([goal(i) for i in range(10)]))
    cache.refresh(np.array([0, 2, 2]), version=1, score=scorer(calls))
    assert calls == [([0, 2], list(range(10)))]
    cache.refresh(np.array([2]), version=1, score=scorer(calls))
    assert len(calls) == 1  # nothing stale
    slots, steps = th.tensor([0, 2, 2]), th.tensor([1, 0, 2])
    np.testing.assert_array_equal(cache.holds(slots, steps, columns).numpy(), truth([0, 2, 2], [1, 0, 2], range(10)))
    # A new goal: only its byte is scored (columns 8 onwards); a new version: everything again.
    cache.columns_of([goal(i) for i in range(11)])
    cache.refresh(np.array([0]), version=1, score=scorer(calls))
    assert calls[-1] == ([0], [8, 9, 10])
    cache.refresh(np.array([0]), version=2, score=scorer(calls))
    assert calls[-1] == ([0], list(range(11)))


def test_a_checkpoint_keeps_the_bits_and_a_pickle_leaves_them_to_be_rescored():
    cache = DecisionCache(N_SLOTS, N_ROWS, 4, th.device("cpu"))
    columns = th.as_tensor(cache.columns_of([goal(i) for i in range(5)]))
    cache.refresh(np.arange(2), version=3, score=scorer([]))
    again = DecisionCache(N_SLOTS, N_ROWS, 4, th.device("cpu"))
    again.columns_of([goal(i) for i in range(5)])
    again.load_state_dict(cache.state_dict(n_stored=2), saved_version=3, version=7)
    np.testing.assert_array_equal(again.scored_version, [7, 7, -1, -1])
    assert th.equal(again.bits, cache.bits)
    calls = []
    again.refresh(np.arange(2), version=7, score=scorer(calls))
    assert calls == []
    unpickled = pickle.loads(pickle.dumps(cache))
    assert not unpickled.bits.any() and (unpickled.scored_version == -1).all() and unpickled.column_goals == cache.column_goals
    unpickled.refresh(np.arange(2), version=3, score=scorer([]))
    assert th.equal(
        unpickled.holds(th.arange(2), th.ones(2, dtype=th.long), columns),
        cache.holds(th.arange(2), th.ones(2, dtype=th.long), columns),
    )
    with pytest.raises(ValueError, match="does not fit this buffer"):
        DecisionCache(N_SLOTS + 1, N_ROWS, 4, th.device("cpu")).load_state_dict(cache.state_dict(2), 3, 3)
