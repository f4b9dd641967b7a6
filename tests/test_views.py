"""The zero-cost kernel views of ftc_gym._views: they alias the parent, keep its
read-only flag, and reject what they cannot view correctly."""

from __future__ import annotations

import numba as nb
import numpy as np
import pytest

from ftc_gym._views import mat, stack, vec


@nb.njit(_nrt=False)
def _write_through(a: np.ndarray) -> float:
    v = vec(a, 2, 3)
    m = mat(a, 10, 2, 3, 5)  # rows a[10:13] and a[15:18]
    for j in range(3):
        v[j] = 100.0 + j
        m[0, j] = 200.0 + j
        m[1, j] = 300.0 + j
    return v.shape[0] * 10.0 + m.shape[0] * m.shape[1]


def test_vec_and_mat_alias_the_parent():
    a = np.zeros(20)
    assert _write_through(a) == 36.0  # shapes (3,) and (2, 3)
    expect = np.zeros(20)
    expect[2:5] = [100, 101, 102]
    expect[10:13] = [200, 201, 202]
    expect[15:18] = [300, 301, 302]
    np.testing.assert_array_equal(a, expect)


@nb.njit(_nrt=False)
def _read_block(a: np.ndarray, out: np.ndarray) -> None:
    m = mat(a, 21, 3, 3, 6)  # the lower-right 3x3 of a row-major 6x6
    for i in range(3):
        for j in range(3):
            out[3 * i + j] = m[i, j]


def test_mat_views_a_sub_block_of_a_read_only_parent():
    big = np.arange(36.0)
    big.setflags(write=False)
    out = np.zeros(9)
    _read_block(big, out)
    np.testing.assert_array_equal(out, big.reshape(6, 6)[3:, 3:].ravel())


@nb.njit(_nrt=False)
def _write_read_only(a: np.ndarray) -> None:
    vec(a, 0, 2)[0] = 1.0


def test_a_view_of_a_read_only_array_is_read_only():
    a = np.zeros(4)
    a.setflags(write=False)
    with pytest.raises(nb.core.errors.TypingError):
        _write_read_only(a)


@nb.njit(_nrt=False)
def _view_2d(a: np.ndarray) -> float:
    return vec(a, 0, 2)[0]


def test_views_need_a_contiguous_1d_parent():
    with pytest.raises(nb.core.errors.TypingError, match="C-contiguous 1-D"):
        _view_2d(np.zeros((2, 2)))
    with pytest.raises(nb.core.errors.TypingError, match="C-contiguous 1-D"):
        _view_2d(np.zeros(8)[::2])


@nb.njit(_nrt=False)
def _stack_sum(n: int) -> float:
    s = stack(16)
    for j in range(16):
        s[j] = j * n
    acc = 0.0
    for j in range(16):
        acc += s[j]
    return acc + s.shape[0]


def test_stack_is_writable_scratch_of_the_literal_length():
    assert _stack_sum(2) == 2.0 * sum(range(16)) + 16.0
    assert _stack_sum(3) == 3.0 * sum(range(16)) + 16.0
