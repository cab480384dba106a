"""The tick's finiteness test: every non-finite entry is caught, in any position of any shape."""

from __future__ import annotations

import numpy as np
import pytest

from qproll.control.finite import all_finite


@pytest.mark.parametrize("shape", [(9,), (4, 4), (18, 9), (0,)])
def test_finite_arrays_pass(shape, rng):
    assert all_finite(rng.normal(scale=1e3, size=shape))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("shape", [(9,), (4, 4), (18, 9)])
def test_one_non_finite_entry_anywhere_fails(bad, shape, rng):
    for flat_index in range(int(np.prod(shape))):
        a = rng.normal(size=shape)
        a.flat[flat_index] = bad
        assert not all_finite(a), (shape, flat_index)


def test_plus_and_minus_infinity_together_fail():
    a = np.zeros(6)
    a[1], a[4] = np.inf, -np.inf
    assert not all_finite(a)


def test_views_are_tested_on_their_own_entries():
    a = np.zeros((4, 4))
    a[3, 3] = np.nan
    assert all_finite(a[:3, :3]) and all_finite(a[::2, ::2][:1]) and not all_finite(a[:, 3])
