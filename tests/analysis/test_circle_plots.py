"""Polar plot and trace CSV of a circular test."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from analysis.circle_tests.metrics import circle_metrics
from analysis.circle_tests.plots import (
    TRACE_CSV_HEADER,
    polar_figure,
    save_polar_png,
    save_trace_csv,
    trace_csv_text,
)
from analysis.circle_tests.simulation import CircleSpec, run_circle_test
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import BALL_CENTER_MM, default_truth, nominal_params
from tests.helpers import BUILTIN

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def test_and_metrics():
    test = run_circle_test(
        ReducedModel(default_truth()),
        NominalModel(nominal_params()),
        CircleSpec(points=72, radius_mm=150.0, center_mm=BALL_CENTER_MM),
        machine=BUILTIN,
    )
    return test, circle_metrics(test)


def test_trace_csv_rows(test_and_metrics):
    test, _ = test_and_metrics
    text = trace_csv_text(test)
    assert text.splitlines()[0] == TRACE_CSV_HEADER
    rows = list(csv.DictReader(io.StringIO(text)))
    assert len(rows) == 144
    assert [r["direction"] for r in rows] == ["ccw"] * 72 + ["cw"] * 72
    angles = np.array([float(r["angle_deg"]) for r in rows])
    np.testing.assert_allclose(angles[:3], [0.0, 5.0, 10.0])
    np.testing.assert_allclose(angles[72:75], [0.0, 355.0, 350.0])
    # commanded points: centre + R (cos φ, sin φ, 0)
    phi = np.radians(angles)
    xyz = np.array([[float(r[k]) for k in ("x_mm", "y_mm", "z_mm")] for r in rows])
    expected = np.array(BALL_CENTER_MM) + 150.0 * np.column_stack(
        [np.cos(phi), np.sin(phi), np.zeros_like(phi)]
    )
    np.testing.assert_allclose(xyz, expected, atol=1e-6)
    radial = np.array([float(r["radial_error_um"]) for r in rows])
    np.testing.assert_allclose(radial[:72], test.ccw.radial_um, atol=1e-6)


def test_polar_png_is_written_once(tmp_path, test_and_metrics):
    test, metrics = test_and_metrics
    path = save_polar_png(test, metrics, tmp_path / "polar.png")
    assert path.read_bytes()[:8] == PNG_MAGIC
    with pytest.raises(InputError, match="exists"):
        save_polar_png(test, metrics, path)
    save_polar_png(test, metrics, path, force=True)
    csv_path = save_trace_csv(test, tmp_path / "trace.csv")
    with pytest.raises(InputError, match="exists"):
        save_trace_csv(test, csv_path)


def test_polar_figure_overlays_both_directions_with_metrics(test_and_metrics):
    test, metrics = test_and_metrics
    fig = polar_figure(test, metrics)
    ax = fig.axes[0]
    labels = [line.get_label() for line in ax.get_lines()]
    assert any(lb.startswith("CCW: G =") for lb in labels)
    assert any(lb.startswith("CW: G =") for lb in labels)
    legend = " ".join(t.get_text() for t in fig.legends[0].get_texts())
    assert f"max |radial error| = {metrics.max_abs_radial_error_um:.1f} µm" in legend
    for word in ("G(b)", "H =", "squareness", "F_max"):
        assert word in legend
    ticks = [t.get_text() for t in ax.get_yticklabels()]
    assert "0 µm" in ticks and any("µm" in t and t != "0 µm" for t in ticks)
