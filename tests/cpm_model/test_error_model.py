"""Error-model files and presets: selection by joint pattern and parameter group."""

from __future__ import annotations

import pytest

from cpm_model.core.exceptions import InputError
from cpm_model.joint_errors.model import (
    JOINT_NAMES,
    ErrorParameter,
    error_model,
    load_error_model,
    parse_error_model,
)


def test_presets_count_every_joint_set():
    # 3 prismatic × 3 + 9 revolute × 4 = 45; placement adds 6 for each of 14 joints
    assert len(error_model("all")) == 3 * 3 + 9 * 4
    assert len(error_model("all+placement")) == 45 + 6 * len(JOINT_NAMES)


def test_glob_and_group_selection_in_chain_order():
    model = parse_error_model(
        '[[errors]]\njoints = "limb*_[AB]"\nparams = ["tilt"]\n'
        '[[errors]]\njoints = ["limb2_P"]\nparams = ["offset", "dir_x"]\n'
    )
    assert model.labels == (
        "limb1_A.tilt",
        "limb1_B.tilt",
        "limb2_P.dir_x",
        "limb2_P.d0",
        "limb2_A.tilt",
        "limb2_B.tilt",
        "limb3_A.tilt",
        "limb3_B.tilt",
    )
    assert ErrorParameter("limb1_A", "tilt").is_angle
    assert not ErrorParameter("limb2_P", "d0").is_angle


def test_file_round_trip(tmp_path):
    path = tmp_path / "weld.toml"
    path.write_text('name = "welds"\n[[errors]]\njoints = "closedloop*"\nparams = ["placement"]\n')
    model = load_error_model(path)
    assert model.name == "welds" and len(model) == 12
    assert error_model(str(path)) == model


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('[[errors]]\njoints = "limb9_*"\nparams = ["axis"]\n', "matches no joint"),
        ('[[errors]]\njoints = "limb1_P"\nparams = ["twist"]\n', "apply to none"),
        ('[[errors]]\njoints = "limb1_P"\n', r"errors\[0\]\.params: missing key"),
        ("name = 3\n[[errors]]\n", "name"),
        ("bogus = 1\n", "bad.toml: bogus: unknown key"),
        ("[[errors\n", "not valid TOML"),
    ],
)
def test_bad_files_name_the_problem(text, words):
    with pytest.raises(InputError, match=words):
        parse_error_model(text, "bad.toml")


def test_missing_file_is_input_error(tmp_path):
    with pytest.raises(InputError, match="none.toml: file not found$"):
        error_model(str(tmp_path / "none.toml"))


def test_shipped_error_models_are_package_data_reachable_by_name():
    """The files in cpm_model/error_models (listed with a glob; pyproject's package data
    names them, so an installed cpm has them; error_models/ of a clone links there)."""
    import fnmatch
    from pathlib import Path

    import cpm_model
    from cpm_model.joint_errors.model import example_error_model_names, example_error_model_path
    from tests.helpers import tomllib

    folder = Path(cpm_model.__file__).parent / "error_models"
    names = sorted(f.stem for f in folder.glob("*.toml"))
    assert list(example_error_model_names()) == names and "twist" in names
    repo = Path(__file__).resolve().parents[2]
    config = tomllib.loads((repo / "pyproject.toml").read_text(encoding="utf-8"))
    patterns = config["tool"]["setuptools"]["package-data"]["cpm_model"]
    for name in names:
        path = example_error_model_path(name)
        assert path == folder / f"{name}.toml"
        assert any(fnmatch.fnmatch(f"error_models/{path.name}", pat) for pat in patterns)
        assert (repo / "error_models" / path.name).resolve() == path.resolve()
        assert len(load_error_model(path)) > 0
    with pytest.raises(InputError, match="error model 'nope': expected one of .*twist"):
        example_error_model_path("nope")
