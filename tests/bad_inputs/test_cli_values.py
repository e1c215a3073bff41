"""Bad command-line values: exit 2, one line naming the option, nothing written."""

from __future__ import annotations

import shutil

import pytest

from .test_cli_corpus import CORPUS, assert_bad

OUT = ["--out", "{out}/o"]

CASES = [
    (["simulate", "ballbar", "--center", "1,2", *OUT], ["--center", "three"]),
    (["simulate", "ballbar", "--center", "a,b,c", *OUT], ["--center", "'a,b,c'"]),
    (["simulate", "ballbar", "--center=1,2,nan", *OUT], ["--center"]),
    (["simulate", "ballbar", "--radii=-100,150", *OUT], ["--radii", "positive radii"]),
    (["simulate", "ballbar", "--radii", "-100,150", *OUT], ["--radii", "--option=VALUE"]),
    (["simulate", "ballbar", "--radii", "0.1,0.15", *OUT], ["--radii", ">= 10 mm", "metres"]),
    (["simulate", "ballbar", "--noise-um=-1", *OUT], ["--noise-um", ">= 0"]),
    (["simulate", "ballbar", "--noise-um", "nan", *OUT], ["--noise-um", "finite"]),
    (["simulate", "ballbar", "--n", "0", *OUT], ["--n", "positive integer"]),
    (["simulate", "position", "--n", "10000000", *OUT], ["--n", "at most"]),
    (["simulate", "position", "--noise-dist", "cauchy", *OUT], ["--noise-dist", "cauchy"]),
    (["simulate", "position", "--seed=-1", *OUT], ["--seed", ">= 0"]),
    (["calibrate", "ballbar", "{bb}", "--monte-carlo", "1", *OUT], ["--monte-carlo", "2"]),
    (["calibrate", "ballbar", "{bb}", "--center", "1;2;3", *OUT], ["--center"]),
    (["circle-test", "--truth", "{params}", "--plane", "XZ", *OUT], ["--plane", "'XZ'"]),
    (["circle-test", "--truth", "{params}", "--radius=-5", *OUT], ["--radius", "> 0 mm"]),
    (["circle-test", "--truth", "{params}", "--center", "1,2", *OUT], ["--center", "'1,2'"]),
    (["circle-test", "--truth", "{params}", "--backlash-um=-1", *OUT], ["--backlash-um", ">= 0"]),
    (["circle-test", "--truth", "{params}", "--points", "3", *OUT], ["--points", "16"]),
    (["circle-test", "--truth", "{params}", "--radius", "1e6", *OUT], ["outside the stroke"]),
    (
        ["circle-test", "--truth", "{params}", "--pivot", "fixed", "--pivot-at-mm=1e9,0,0", *OUT],
        ["--pivot-at-mm", "< 100000 (100 m)", "'1e9,0,0'"],
    ),
    (["plan", "ballbar", "--center=0,0,1e5", *OUT], ["--center", "< 100000"]),
    (["fk", "--params", "{params}", "1", "2"], ["required", "D3"]),
    (["fk", "--params", "{params}", "1", "x", "3"], ["D2", "invalid float value: 'x'"]),
    (["ik", "--params", "{params}", "1", "inf", "3"], ["X Y Z", "finite"]),
    (["verify", "--seed=-3"], ["--seed", ">= 0"]),
    (["verify", "--tolerance-mm", "0"], ["--tolerance-mm", "> 0 mm"]),
    (["reproduce", "--verify-samples", "0", *OUT], ["--verify-samples", ">= 1"]),
    (["reproduce", "--seed=-1", *OUT], ["--seed", ">= 0"]),
    (["twist-study", "--max-twist-deg", "nan", *OUT], ["--max-twist-deg", "finite"]),
    (["twist-study", "--stiffness", "0", *OUT], ["--stiffness", "> 0"]),
    (["urdf", "--stem", "../evil", *OUT], ["--stem", "'../evil'"]),
    (["export", "--params", "{params}", "--format", "sdf", "--out", "{out}/x.sdf"], ["--format"]),
    (["export", "--params", "{params}", "--format", "urdf", "--out", "{out}/x.xml"], [".urdf"]),
    (["codegen", "--params", "{params}"], ["--out"]),
    (["no-such-command"], ["invalid choice"]),
    ([], ["COMMAND"]),
]


@pytest.mark.parametrize("argv, fragments", CASES, ids=[" ".join(c[0][:3]) for c in CASES])
def test_bad_value_exits_2_with_one_line(tmp_path, capsys, argv, fragments):
    shutil.copyfile(CORPUS / "bb_good.csv", tmp_path / "bb.csv")
    shutil.copyfile(CORPUS / "params_good.json", tmp_path / "p.json")
    values = {"{bb}": tmp_path / "bb.csv", "{params}": tmp_path / "p.json", "{out}": tmp_path}
    filled = []
    for arg in argv:
        for key, value in values.items():
            arg = arg.replace(key, str(value))
        filled.append(arg)
    assert_bad(filled, capsys, tmp_path, fragments)
