"""Report sentences that draw a conclusion from computed values state the values they
draw it from, and say which error model and which measure of bias they belong to."""

from __future__ import annotations

from analysis.error_studies.misspecification import _bias_sentences
from analysis.error_studies.parallelism_report import _verdict


def _campaign(z_twists: float, theta_deg: float, dq_um: float) -> dict:
    return {
        "poses": 32,
        "seed": 1,
        "max_abs_z_twists": z_twists,
        "kinematic_error_max_abs": {"theta_deg": theta_deg, "dq_um": dq_um},
    }


def test_twist_verdict_is_scoped_to_the_twists_of_its_model():
    cases = {"the bearing ratio": _campaign(18.0, 0.01, 20.0)}
    cases["the stress-free pose"] = _campaign(1.0, 0.015, 74.0)
    text = _verdict(cases, _campaign(0.8, 0.0022, 17.0))
    assert text.startswith("Judged by the twists of this first-order, twist-only model")
    assert "(32 poses, one noisy campaign, seed 1)" in text
    assert "the bearing ratio must be known or fitted (twists off by more than 3 σ)" in text
    assert "the stress-free pose left out keeps the twists within 3 σ" in text
    # what a case within 3 σ does to the kinematic parameters, beside the right model
    assert "by up to 0.015° (θ) and 74 µm (δq)" in text and "(0.0022° and 17 µm" in text
    assert "cpm errors study --errors FILE --misspec" in text


def test_twist_verdict_follows_the_threshold():
    text = _verdict({"the stress-free pose": _campaign(3.5, 0.1, 9.0)}, _campaign(1, 0, 0))
    assert "the stress-free pose must be known or fitted" in text and "within 3 σ" not in text


def test_misspecification_sentences_name_the_parameter_of_the_largest_bias():
    section = {
        "truth": {"error_model": "twist"},
        "cases": [
            {
                "case": "wrong stress-free pose",
                "bias_sigma": {"s1": None, "theta_z": 4.08, "theta_x": -10.63, "dq_x": -4.1},
                "combination_bias_sigma": [2.2, -3.7, 0.5],
            },
            {
                "case": "plane model only",
                "bias_sigma": {"theta_z": 109.4},
                "combination_bias_sigma": [],
            },
        ],
    }
    lines = _bias_sentences(section)
    assert "nonlinear compliant fit of `twist`" in lines[0] and "every parameter" in lines[0]
    assert lines[1] == (
        "- wrong stress-free pose: kinematic parameters up to 10.6 σ (theta_x), "
        "error combinations up to 3.7 σ"
    )
    assert lines[2] == "- plane model only: kinematic parameters up to 109 σ (theta_z)"
