"""Machine drawing: body placements against the plane model, a non-blank PNG."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import imread

from analysis.drawings.machine_drawing import body_placements, draw_machine, shape_polygons_mm
from cpm_model.core.exceptions import InputError
from cpm_model.machines.machine_file import default_machine, example_machine_path, load_machine

MACHINES = example_machine_path("long_strokes").parent  # the example machines cpm ships


@pytest.mark.parametrize("name", ["default", "flipped_elbow"])
def test_placements_put_the_platform_on_the_plane_model(name):
    spec = default_machine() if name == "default" else load_machine(MACHINES / f"{name}.toml")
    geometry = spec.geometry()
    for d in ([0.0, 0.0, 0.0], list(spec.strokes_mm), [10.0, 200.0, 150.0]):
        placements = body_placements(spec, d)
        p_mm = spec.platform_mm(np.array(d))
        np.testing.assert_allclose(placements["platform"].translation * 1000.0, p_mm, atol=1e-9)
        np.testing.assert_allclose(placements["platform"].rotation, np.eye(3), atol=1e-12)
        for i, limb in enumerate(geometry.limbs, start=1):
            b_mm = placements[f"limb{i}_link3"].translation * 1000.0
            np.testing.assert_allclose(b_mm, p_mm + limb.attach_mm, atol=1e-9)
            s_mm = placements[f"limb{i}_slider"].translation * 1000.0
            np.testing.assert_allclose(s_mm, limb.slider_mm(d[i - 1]), atol=1e-9)


def test_platform_plate_is_drawn_at_the_platform_point():
    spec = default_machine()
    d = [100.0, 300.0, 50.0]
    polygons, roles = shape_polygons_mm(spec, d)
    plate = np.vstack([p for p, r in zip(polygons, roles, strict=True) if r == "plate"])
    centre = 0.5 * (plate.min(axis=0) + plate.max(axis=0))
    np.testing.assert_allclose(centre, spec.platform_mm(np.array(d)), atol=1e-6)


def test_draw_machine_writes_a_picture_with_the_links(tmp_path):
    path = draw_machine(default_machine(), [0.0, 400.0, 300.0], tmp_path / "machine.png")
    image = imread(path)
    assert image.ndim == 3 and image.shape[0] > 300 and image.shape[1] > 300
    rgb = image[..., :3]
    orange = (rgb[..., 0] > 0.6) & (rgb[..., 1] > 0.25) & (rgb[..., 1] < 0.5) & (rgb[..., 2] < 0.15)
    assert orange.sum() > 500  # link tubes are visible
    with pytest.raises(InputError, match="--force"):
        draw_machine(default_machine(), None, path)


@pytest.mark.parametrize("reading", [[0.0, 0.0, 301.0], [-1.0, 0.0, 0.0], [1.0, 2.0]])
def test_readings_outside_the_stroke_box_are_refused(tmp_path, reading):
    with pytest.raises(InputError, match="reading"):
        draw_machine(default_machine(), reading, tmp_path / "m.png")
    assert not (tmp_path / "m.png").exists()
