"""The kernels' arguments in one form: C-contiguous, writable float64, the caller's array
never changed; one counter type up to 65535 points."""

from __future__ import annotations

import numpy as np

from localizers.hough._kernel_args import COUNTER_MAX_POINTS, counter_dtype, kernel_input


def test_a_kernel_ready_array_is_passed_as_it_is() -> None:
    a = np.zeros((5, 2))
    assert kernel_input(a) is a


def test_a_read_only_scan_is_copied_and_left_read_only() -> None:
    a = np.arange(10.0).reshape(5, 2)
    a.flags.writeable = False
    out = kernel_input(a)
    assert out.flags.writeable
    assert out.flags.c_contiguous
    assert not a.flags.writeable
    assert not np.shares_memory(out, a)
    np.testing.assert_array_equal(out, a)


def test_other_layouts_and_types_become_c_contiguous_float64() -> None:
    f = np.asfortranarray(np.arange(12.0).reshape(6, 2))
    strided = np.arange(20.0).reshape(10, 2)[::2]
    ints = np.arange(6).reshape(3, 2)
    for a in (f, strided, ints, [[1, 2], [3, 4]]):
        out = kernel_input(a)
        assert out.dtype == np.float64
        assert out.flags.c_contiguous
        assert out.flags.writeable
        np.testing.assert_array_equal(out, np.asarray(a, dtype=np.float64))


def test_counters_are_one_type_until_they_could_overflow() -> None:
    assert {counter_dtype(n) for n in (0, 1, 255, 256, COUNTER_MAX_POINTS)} == {np.uint16}
    assert counter_dtype(COUNTER_MAX_POINTS + 1) == np.uint32
    assert np.iinfo(counter_dtype(COUNTER_MAX_POINTS)).max >= COUNTER_MAX_POINTS
