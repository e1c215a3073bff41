"""cpm_model.core.validation: checked values, read-only arrays and one-line messages naming the
input."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np
import pytest

from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import (
    bounded_vector,
    check_fields,
    frozen_rows,
    frozen_vector,
    noise_level_um,
    positive_int,
    read_only,
    vector3,
)


@dataclass(frozen=True)
class _Probe:
    offset_mm: object
    count: object

    def __post_init__(self) -> None:
        check_fields(self, offset_mm=(vector3, "offset"), count=positive_int)


def test_check_fields_stores_checked_values_in_order_and_names_them():
    probe = _Probe([1, 2, 3], np.int64(4))
    assert probe.offset_mm.tolist() == [1.0, 2.0, 3.0] and not probe.offset_mm.flags.writeable
    assert type(probe.count) is int and probe.count == 4
    with pytest.raises(InputError, match=r"^offset: expected 3 numbers, got 2$"):
        _Probe([1, 2], 0)  # the first field is checked first
    with pytest.raises(InputError, match=r"^count: expected a positive integer, got True$"):
        _Probe([1, 2, 3], True)


def test_scalar_checks():
    assert noise_level_um("0.5") == 0.5 and noise_level_um(0) == 0.0
    with pytest.raises(InputError, match=r"^noise_um: expected a finite noise level >= 0 µm"):
        noise_level_um(-1e-9)
    with pytest.raises(InputError, match=r"^sigma: expected a number of µm, got 'x'$"):
        noise_level_um("x", "sigma")
    with pytest.raises(InputError, match="n: expected a positive integer, got 1.0"):
        positive_int(1.0, "n")


def test_array_checks():
    rows = frozen_rows([[1, 2, 3], [4, 5, 6]], "d_mm")
    assert rows.shape == (2, 3) and not rows.flags.writeable
    with pytest.raises(InputError, match=r"\[n x 3\] array with n >= 1, got shape \(2,\)"):
        frozen_rows([1, 2], "d_mm")
    with pytest.raises(InputError, match="d_mm: expected finite numbers"):
        frozen_rows([[1, 2, np.nan]], "d_mm")
    positive = partial(bounded_vector, size=3, low=0.0, strict=True, unit="mm")
    with pytest.raises(
        InputError, match=r"^pitch_mm: expected values > 0 mm, got \[1.0, 0.0, 2.0\]$"
    ):
        positive([1, 0, 2], name="pitch_mm")
    source = np.ones(3)
    copy = read_only(source)
    source[0] = 5.0
    assert copy.tolist() == [1.0, 1.0, 1.0] and not copy.flags.writeable


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_frozen_vector_finite(bad):
    # Values whose squares overflow are finite and accepted; NaN and inf are refused.
    big = frozen_vector([1e200, -1e300, 2.0], 3, "x")
    assert big.tolist() == [1e200, -1e300, 2.0] and not big.flags.writeable
    with pytest.raises(InputError, match=r"^x: expected finite numbers, got \[1e\+300, "):
        frozen_vector([1e300, bad, 2.0], 3, "x")
    with pytest.raises(InputError, match="^x: expected finite numbers"):
        frozen_vector([0.0, bad], 2, "x")
