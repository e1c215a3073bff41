"""Report units of the fit variables against each layout's own fit units."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cpm_model.core.exceptions import CpmError
from cpm_model.kinematics.fit_layout import FIT_LAYOUT, SCALE_LAYOUT
from cpm_model.kinematics.report_units import report_rows, report_unit

# a fit unit → (report unit, how many of it make one fit unit)
_EXPECTED = {"1": ("ppm", 1e6), "rad": ("deg", 180.0 / math.pi), "mm": ("um", 1000.0)}


@pytest.mark.parametrize("layout", [FIT_LAYOUT, SCALE_LAYOUT])
@pytest.mark.parametrize("with_dl", [False, True])
def test_every_fit_variable_is_reported_in_the_unit_of_its_fit_unit(layout, with_dl):
    names, units = layout.names(with_dl), layout.units(with_dl)
    assert len(names) == len(units)
    for name, fit_unit in zip(names, units, strict=True):
        unit, factor = report_unit(name)
        assert (unit, pytest.approx(factor, rel=1e-15)) == _EXPECTED[fit_unit], name


def test_rows_scale_each_column_and_keep_a_missing_column_missing():
    names = FIT_LAYOUT.names(True)
    values = np.arange(1.0, len(names) + 1.0)
    rows = report_rows(names, "parameter", {"sigma": values, "reference": None})
    assert [row["parameter"] for row in rows] == list(names)
    for row, v, fit_unit in zip(rows, values, FIT_LAYOUT.units(True), strict=True):
        unit, factor = _EXPECTED[fit_unit]
        assert row["unit"] == unit
        assert row["sigma"] == pytest.approx(v * factor, rel=1e-15)
        assert row["reference"] is None


@pytest.mark.parametrize("name", ["gamma1", "d0_x", "theta", "s", "s4", ""])
def test_a_name_that_is_not_a_fit_variable_is_refused(name):
    with pytest.raises(CpmError, match="not a fit variable"):
        report_unit(name)
