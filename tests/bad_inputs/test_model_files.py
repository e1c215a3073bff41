"""Bad robot descriptions from the corpus: one-line ModelFileError naming the file
and the frame, link, key or declaration (URDF + loop YAML, MJCF, URDF → CasADi)."""

from __future__ import annotations

import os

import pytest

from cpm_model.core.exceptions import InputError, ModelFileError
from cpm_model.descriptions.loading import load_closed_loop_model, load_mjcf_model
from cpm_model.descriptions.urdf_chain import UrdfChain

from .test_cli_corpus import CORPUS

GOOD_URDF, GOOD_YAML = CORPUS / "robot_good.urdf", CORPUS / "loop_good.yaml"

PAIRS = [
    ("robot_good.urdf", "loop_missing_frame.yaml", "loop_missing_frame.yaml", "'closedloop9_B'"),
    ("robot_good.urdf", "loop_3d_closure.yaml", "type[0]", "expected 6d"),
    ("robot_good.urdf", "loop_no_name_mot.yaml", "loop_no_name_mot", "missing key 'name_mot'"),
    ("robot_good.urdf", "loop_not_yaml.yaml", "line 2", "not valid YAML"),
    ("robot_dangling_link.urdf", "loop_good.yaml", "link 'orphan'", "dangling"),
    ("robot_undefined_parent.urdf", "loop_good.yaml", "joint 'fix_b'", "'slider_z'"),
    ("robot_entities.urdf", "loop_good.yaml", "robot_entities.urdf", "entity declarations"),
    ("robot_external_entity.urdf", "loop_good.yaml", "robot_external_entity", "entity"),
    ("robot_external_dtd.urdf", "loop_good.yaml", "robot_external_dtd.urdf", "DOCTYPE"),
    ("robot_not_xml.urdf", "loop_good.yaml", "robot_not_xml.urdf", "not well-formed XML"),
    ("garbage.bin", "loop_good.yaml", "garbage.bin", "XML"),
    ("robot_good.urdf", "garbage.bin", "garbage.bin", "YAML"),
    ("robot_good.urdf", "no_such.yaml", "no_such.yaml", "file not found"),
    ("robot_good.urdf", "loop_nested.yaml", "loop_nested.yaml", "nested too deeply"),
    ("robot_good.urdf", "loop_alias_cycle.yaml", "loop_alias_cycle.yaml", "nested too deeply"),
]


def test_the_corpus_base_pair_loads():
    model = load_closed_loop_model(GOOD_URDF, GOOD_YAML)
    assert model.closure_pairs == (("closedloop1_A", "closedloop1_B"),)


@pytest.mark.parametrize("urdf, loop, where, what", PAIRS, ids=[f"{u}+{y}" for u, y, *_ in PAIRS])
def test_bad_urdf_yaml_pair(urdf, loop, where, what):
    with pytest.raises(ModelFileError) as info:
        load_closed_loop_model(CORPUS / urdf, CORPUS / loop)
    message = str(info.value)
    assert "\n" not in message and where in message and what in message, message
    assert isinstance(info.value, InputError)  # exit code 2 through the CLI


@pytest.mark.parametrize(
    "name, what",
    [
        ("robot_entities.urdf", "declares entities"),
        ("robot_external_entity.urdf", "external entity"),
        ("robot_external_dtd.urdf", "external DTD"),
        ("robot_dangling_link.urdf", "exactly one root link"),
        ("robot_undefined_parent.urdf", "'slider_z' does not exist"),
    ],
)
def test_bad_urdf_for_the_casadi_chain(name, what):
    with pytest.raises(ModelFileError, match=what) as info:
        UrdfChain.from_file(CORPUS / name)
    assert str(info.value).startswith(str(CORPUS / name))


def test_mjcf_with_entities_is_refused():
    with pytest.raises(ModelFileError, match="DOCTYPE/entity declarations are not allowed"):
        load_mjcf_model(CORPUS / "mjcf_entities.xml")


@pytest.mark.parametrize("kind", ["fifo", "directory", "loop"])
@pytest.mark.parametrize("which", ["urdf", "yaml", "chain"])
def test_robot_files_are_read_only_when_regular(tmp_path, kind, which):
    """A FIFO (would block), a directory or a link loop as a robot file: one line, at once."""

    bad = tmp_path / f"bad.{'yaml' if which == 'yaml' else 'urdf'}"
    if kind == "fifo":
        os.mkfifo(bad)
    elif kind == "directory":
        bad.mkdir()
    else:
        bad.symlink_to(bad.name)
    with pytest.raises(ModelFileError) as info:
        if which == "chain":
            UrdfChain.from_file(bad)
        elif which == "urdf":
            load_closed_loop_model(bad, GOOD_YAML)
        else:
            load_closed_loop_model(GOOD_URDF, bad)
    message = str(info.value)
    expected = {"fifo": "a FIFO", "directory": "is a directory", "loop": "symbolic link loop"}
    assert message.startswith(f"{bad}: ") and expected[kind] in message, message
    assert "\n" not in message
