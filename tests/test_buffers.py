"""The run-buffer pool: a released log is reused, one still referred to never is."""

import numpy as np
import pytest

from spacehil import _buffers, run

SC = "scenarios/virtual_wall.toml"


@pytest.fixture(autouse=True)
def _empty_pool():
    _buffers.release_all()
    yield
    _buffers.release_all()


def test_a_released_buffer_is_reused_and_a_held_one_is_not():
    a, reused = _buffers.take_buffer((100, 7))
    assert not reused
    b, reused_b = _buffers.take_buffer((100, 7))
    assert not reused_b and b is not a  # a is still held here
    view = a[10:20, 2]
    del a
    c, reused_c = _buffers.take_buffer((100, 7))
    assert not reused_c  # a's view keeps a alive
    del view, b
    d, reused_d = _buffers.take_buffer((100, 7))
    assert reused_d
    e, reused_e = _buffers.take_buffer((100, 8))  # another shape: fresh
    assert not reused_e and e.shape == (100, 8)
    del c, d, e


def test_the_pool_keeps_at_most_pool_bytes():
    n = _buffers.POOL_BYTES // (8 * 1000) // 2 + 1  # rows of a buffer over half the cap
    held = [_buffers.take_buffer((n, 1000))[0] for _ in range(3)]
    assert sum(b.nbytes for b in _buffers._POOL) <= _buffers.POOL_BYTES
    big, _ = _buffers.take_buffer((_buffers.POOL_BYTES // 8 + 1,))
    assert all(b is not big for b in _buffers._POOL)  # too large to be pooled
    del held, big


def test_a_kept_result_is_never_overwritten_by_a_later_run():
    first = run(SC, "paper", truth=False, duration_s=2.0)
    t_col = first.series["mea_Fx_N"]
    copy = first.log.copy()
    address = first.log.__array_interface__["data"][0]
    del first  # only its column is left, and that keeps the buffer
    second = run(SC, "paper", truth=False, duration_s=2.0, seed=7)
    assert not np.shares_memory(second.log, t_col)
    np.testing.assert_array_equal(t_col, copy[:, list(second.series).index("mea_Fx_N")])
    del t_col
    third = run(SC, "paper", truth=False, duration_s=2.0)  # the first's buffer is free now
    assert third.log.__array_interface__["data"][0] == address  # reused
    np.testing.assert_array_equal(third.log, copy)  # same scenario: the same log, bit for bit
    assert (
        third.summary["collisions"]
        == run(SC, "paper", truth=False, duration_s=2.0).summary["collisions"]
    )
