"""The per-process memos: newest kept, values or identities, mutable keys never kept."""

from __future__ import annotations

from butterfly_robot._memo import Memo


def test_by_value_keeps_equal_keys_and_drops_the_oldest():
    memo: Memo[object] = Memo(2, by_value=True)
    a = memo.get((1.0, "x"), object)
    assert memo.get((1.0, "x"), object) is a
    memo.get((2.0,), object)
    memo.get((3.0,), object)  # (1.0, "x") is the oldest of three: dropped
    assert memo.get((1.0, "x"), object) is not a


def test_a_key_that_cannot_be_hashed_is_built_each_time():
    # A list in a key could change under the memo after it was kept.
    memo: Memo[object] = Memo(4, by_value=True)
    assert memo.get(([1.0],), object) is not memo.get(([1.0],), object)


def test_by_identity_compares_objects_by_identity_and_numbers_by_value():
    memo: Memo[object] = Memo(4, by_value=False)
    model = object()
    first = memo.get((model, 1000.0), object)
    assert memo.get((model, 1000.0), object) is first
    assert memo.get((object(), 1000.0), object) is not first
    assert memo.get((model, 1000), object) is not first  # int is not float
