"""The ball-bar instrument's range check and the set-up procedure of a campaign."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.ballbar_fits.fit import fit_ballbar
from calibration.campaigns.instrument_setup import (
    BallbarInstrument,
    located_pivot_mm,
    setup_truth,
    simulate_ballbar_setup,
)
from calibration.campaigns.simulation import ballbar_pattern, simulate_ballbar
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, default_truth
from tests.helpers import BUILTIN


def test_default_campaign_without_setup_leaves_the_range():
    """The ball at q̄ + δq of the paper: 21 of 32 readings are more than 1 mm off."""
    meas = simulate_ballbar(default_truth(), seed=0, machine=BUILTIN)
    instrument = BallbarInstrument.of(BUILTIN)
    bad = instrument.out_of_range(meas.length_mm)
    deviation = meas.length_mm - ballbar_pattern(BUILTIN).radius_mm
    assert np.array_equal(bad, np.abs(deviation) > 1.0)
    assert int(np.sum(bad)) == 21
    with pytest.raises(InputError, match=r"row 3: length 98\.8\d+ mm .* ±1 mm"):
        instrument.check(meas)
    instrument.check(meas, widen_mm=1.7)  # explicit widening accepts it


def test_setup_keeps_every_reading_in_range():
    meas, placed = simulate_ballbar_setup(default_truth(), seed=0, machine=BUILTIN)
    deviation = meas.length_mm - ballbar_pattern(BUILTIN).radius_mm
    assert np.all(np.abs(deviation) < 1.0)
    # the ball sits where the nominal command to q̄ takes the true machine
    q = np.array(BALL_CENTER_MM)
    expected = ReducedModel(default_truth()).forward(q - np.array(D0_MM))
    np.testing.assert_allclose(q + placed.dq_mm, expected, atol=1e-12)


def test_centring_error_moves_the_pivot_by_itself():
    truth = default_truth()
    base = located_pivot_mm(truth, controller=None, center_mm=BALL_CENTER_MM)
    moved = located_pivot_mm(
        truth, centring_error_um=(3.0, -2.0, 1.0), controller=None, center_mm=BALL_CENTER_MM
    )
    np.testing.assert_allclose(moved - base, [0.003, -0.002, 0.001], atol=1e-12)


def test_fit_after_setup_recovers_the_located_pivot():
    """The fit identifies the located pivot (within a few σ of ~1-2 µm) and θ."""
    meas, placed = simulate_ballbar_setup(default_truth(), seed=3, machine=BUILTIN)
    fit = fit_ballbar(meas, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
    np.testing.assert_allclose(fit.params.dq_mm, placed.dq_mm, atol=8e-3)
    np.testing.assert_allclose(fit.params.theta_rad, placed.theta_rad, atol=2e-5)


def test_setup_with_a_calibrated_controller_puts_the_ball_at_q_bar():
    """A controller that knows the truth drives the machine exactly to q̄: δq = 0."""
    truth = default_truth()
    placed = setup_truth(truth, controller=ReducedModel(truth), center_mm=BALL_CENTER_MM)
    np.testing.assert_allclose(placed.dq_mm, 0.0, atol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"range_mm": 0.0}, "range_mm"),
        ({"nominal_lengths_mm": (100.0, 101.0)}, "closer than twice"),
        ({"nominal_lengths_mm": (1.0,)}, "nominal_lengths_mm"),
        ({"accuracy_um": -1.0}, "accuracy_um"),
    ],
)
def test_instrument_rejects_bad_values(kwargs, match):
    with pytest.raises(InputError, match=match):
        BallbarInstrument(
            **{"nominal_lengths_mm": (100.0, 150.0), "range_mm": 1.0, "accuracy_um": 0.5, **kwargs}
        )


def test_check_refuses_negative_widening():
    with pytest.raises(InputError, match="widen_mm"):
        BallbarInstrument.of(BUILTIN).check([100.0], widen_mm=-1.0)
