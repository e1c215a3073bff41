"""Data safety of every command that writes.

Inputs are never overwritten (even with --force, also through a link); existing
outputs need --force; an output that cannot be written (permission, disk full,
a file where a folder should be) is exit 2 with one line; Ctrl-C is exit 130;
a failed run leaves no output behind.
"""

from __future__ import annotations

import errno
import os
import shutil
import stat
from pathlib import Path

import pytest

import cpm_model.core.guarded_files as files
from cpm_cli.main import main
from tests.refusals import disk_full_for

from .test_cli_corpus import CORPUS, assert_bad


@pytest.fixture
def work(tmp_path):
    """tmp_path with bb.csv, pos.csv and p.json copied from the corpus."""
    shutil.copyfile(CORPUS / "bb_good.csv", tmp_path / "bb.csv")
    shutil.copyfile(CORPUS / "pos_good.csv", tmp_path / "pos.csv")
    shutil.copyfile(CORPUS / "params_good.json", tmp_path / "p.json")
    return tmp_path


# ------------------------------------------------------------ inputs are never outputs
def _input_is_output_cases(w: Path):
    return [
        ["calibrate", "ballbar", f"{w}/bb.csv", "--out", f"{w}/bb.csv", "--force"],
        ["calibrate", "position", f"{w}/pos.csv", "--out", f"{w}/pos.csv", "--force"],
        ["calibrate", "position", f"{w}/pos.csv", "--out", f"{w}/link.csv", "--force"],
        ["simulate", "ballbar", "--truth", f"{w}/p.json", "--out", f"{w}/p.json", "--force"],
        ["simulate", "position", "--truth", f"{w}/p.json", "--out", f"{w}/p.json", "--force"],
        ["codegen", "--params", f"{w}/c/README.md", "--out", f"{w}/c", "--force"],
        ["circle-test", "--truth", f"{w}/m/metrics.json", "--out", f"{w}/m", "--force"],
        ["circle-test", "--truth", f"{w}/p.json", "--controller", f"{w}/m/trace.csv"]
        + ["--out", f"{w}/m", "--force"],
        ["export", "--params", f"{w}/r.yaml", "--format", "urdf", "--out", f"{w}/r.urdf"]
        + ["--force"],
    ]


@pytest.mark.parametrize("k", range(9))
def test_an_input_is_never_overwritten_even_with_force(work, capsys, k):
    (work / "link.csv").symlink_to(work / "pos.csv")
    for folder, name in (("c", "README.md"), ("m", "metrics.json"), ("m", "trace.csv")):
        (work / folder).mkdir(exist_ok=True)
        shutil.copyfile(work / "p.json", work / folder / name)
    shutil.copyfile(work / "p.json", work / "r.yaml")
    argv = _input_is_output_cases(work)[k]
    assert_bad(argv, capsys, work, ["is the input file", "even with --force"])


# ------------------------------------------------------------ existing outputs
def _writers(w: Path):
    """(argv without --force, the output that must survive) for every writing command."""
    return [
        (["simulate", "ballbar", "--out", f"{w}/o.csv"], w / "o.csv"),
        (["simulate", "position", "--out", f"{w}/o.csv"], w / "o.csv"),
        (["calibrate", "ballbar", f"{w}/bb.csv", "--out", f"{w}/o.json"], w / "o.json"),
        (["calibrate", "position", f"{w}/pos.csv", "--out", f"{w}/o.json"], w / "o.json"),
        (["circle-test", "--truth", f"{w}/p.json", "--out", f"{w}/d"], w / "d" / "trace.csv"),
        (["codegen", "--params", f"{w}/p.json", "--out", f"{w}/d"], w / "d" / "example.c"),
        (
            ["export", "--params", f"{w}/p.json", "--format", "urdf", "--out", f"{w}/o.urdf"],
            w / "o.yaml",
        ),
        (
            ["export", "--params", f"{w}/p.json", "--format", "mjcf", "--out", f"{w}/o.xml"],
            w / "o.xml",
        ),
        (["urdf", "--out", f"{w}/d"], w / "d" / "cpm.yaml"),
        (["reproduce", "--out", f"{w}/d"], w / "d" / "summary.json"),
        (["twist-study", "--quick", "--out", f"{w}/d"], w / "d" / "twist.md"),
    ]


WRITERS = [
    "simulate-ballbar",
    "simulate-position",
    "calibrate-ballbar",
    "calibrate-position",
    "circle-test",
    "codegen",
    "export-urdf",
    "export-mjcf",
    "urdf",
    "reproduce",
    "twist-study",
]


@pytest.mark.parametrize("k", range(len(WRITERS)), ids=WRITERS)
def test_existing_output_is_refused_without_force(work, capsys, k):
    argv, existing = _writers(work)[k]
    existing.parent.mkdir(exist_ok=True)
    existing.write_text("keep me\n")
    assert_bad(argv, capsys, work, [str(existing), "exists; pass --force"])


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "ballbar", "--out", "{w}/file/o.csv"],
        ["calibrate", "position", "{w}/pos.csv", "--out", "{w}/file/o.json"],
        ["circle-test", "--truth", "{w}/p.json", "--out", "{w}/file"],
        ["codegen", "--params", "{w}/p.json", "--out", "{w}/file"],
        ["export", "--params", "{w}/p.json", "--format", "mjcf", "--out", "{w}/file/o.xml"],
        ["urdf", "--out", "{w}/file/sub"],
        ["reproduce", "--out", "{w}/file"],
        ["twist-study", "--quick", "--out", "{w}/file"],
    ],
    ids=lambda argv: argv[0],
)
def test_output_where_a_folder_is_a_file(work, capsys, argv):
    (work / "file").write_text("a file\n")
    argv = [a.replace("{w}", str(work)) for a in argv]
    assert_bad(argv, capsys, work, [str(work / "file")])


def test_output_folder_missing_or_a_directory(work, capsys):
    base = ["calibrate", "position", str(work / "pos.csv"), "--out"]
    assert_bad([*base, str(work / "nodir" / "o.json")], capsys, work, ["does not exist"])
    (work / "d").mkdir()
    assert_bad([*base, str(work / "d")], capsys, work, ["is a directory"])


def test_a_device_is_not_replaced_even_with_force(work, capsys):
    argv = ["simulate", "position", "--n", "5", "--out", os.devnull, "--force"]
    assert_bad(argv, capsys, work, [os.devnull, "not a regular file"])
    assert stat.S_ISCHR(os.stat(os.devnull).st_mode)


@pytest.mark.parametrize("target", ["/dev/null", "/dev/stdout", "proc-fd"])
def test_force_never_replaces_a_link_into_dev_proc_or_sys(work, capsys, target):
    """A link in tmp_path to /dev/null, to /dev/stdout (-> /proc/self/fd/1) or to
    /proc/self/fd/N of an open regular file (what /dev/stdout is when the output is
    redirected): refused with --force, the link kept; the real /dev is not touched."""
    redirected = work / "redirected.txt"
    with redirected.open("w") as fh:
        if target == "proc-fd":
            target = f"/proc/self/fd/{fh.fileno()}"
        link = work / "out.csv"
        link.symlink_to(target)
        argv = ["simulate", "ballbar", "--n", "5", "--out", str(link), "--force"]
        assert_bad(argv, capsys, work, [str(link)])
        assert os.readlink(link) == target
    assert redirected.read_text() == ""


def test_no_output_goes_through_a_folder_link_into_dev(work, capsys):
    (work / "d").symlink_to("/dev")
    out = work / "d" / "cpm-test-output.csv"
    argv = ["simulate", "ballbar", "--n", "5", "--out", str(out), "--force"]
    assert_bad(argv, capsys, work, [str(out), "leads into /dev/cpm-test-output.csv"])
    assert not os.path.lexists("/dev/cpm-test-output.csv")


def test_force_still_replaces_a_regular_file_and_a_link_to_one(work, capsys):
    out, link = work / "old.csv", work / "link.csv"
    out.write_text("old\n")
    link.symlink_to(out)
    for path in (out, link):
        assert main(["simulate", "ballbar", "--n", "5", "--out", str(path), "--force"]) == 0
        assert path.read_text().startswith("d1_mm,d2_mm,d3_mm,length_mm")
    capsys.readouterr()


# ------------------------------------------------------------ OSError, Ctrl-C, failures
def _permission_denied(*args, **kwargs):
    raise PermissionError(errno.EACCES, "Permission denied")


def _disk_full_fdopen(real):
    class _Full:
        def __init__(self, fd, *args, **kwargs):
            self._fh = real(fd, *args, **kwargs)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self._fh.close()

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

    return _Full


@pytest.mark.parametrize("k", [1, 3, 4, 8], ids=[WRITERS[k] for k in (1, 3, 4, 8)])
@pytest.mark.parametrize("failure", ["permission", "disk-full"])
def test_write_errors_exit_2_with_one_line_and_leave_nothing(work, capsys, monkeypatch, k, failure):
    argv, _ = _writers(work)[k]
    if failure == "permission":
        monkeypatch.setattr(files.tempfile, "mkstemp", _permission_denied)
        reason = "Permission denied"
    else:
        monkeypatch.setattr(files.os, "fdopen", _disk_full_fdopen(os.fdopen))
        reason = "No space left on device"
    assert_bad(argv, capsys, work, ["cannot write", reason])


def test_oserror_escaping_a_command_is_one_line(work, capsys, monkeypatch):
    import calibration.campaigns.measurements as measurements

    def boom(path, *args, **kwargs):
        raise OSError(errno.EIO, "Input/output error", str(path))

    monkeypatch.setattr(measurements, "_read_text", boom)  # under every reader of a campaign
    argv = ["calibrate", "position", str(work / "pos.csv"), "--out", str(work / "o.json")]
    assert_bad(argv, capsys, work, [str(work / "pos.csv"), "Input/output error"])


def test_ctrl_c_while_writing_exits_130_and_leaves_nothing(work, capsys, monkeypatch):
    def interrupted(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(files, "_publish", interrupted)
    for argv, _ in (_writers(work)[3], _writers(work)[4]):
        assert_bad(argv, capsys, work, ["interrupted"], code=130)


def test_ctrl_c_while_computing_exits_130(work, capsys, monkeypatch):
    import calibration.position_fits.fit as position

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(position, "fit_position", interrupted)
    argv, _ = _writers(work)[3]
    assert_bad(argv, capsys, work, ["interrupted"], code=130)


def test_a_multi_file_output_is_all_or_nothing(work, capsys, monkeypatch):
    disk_full_for(monkeypatch, "_stage", "polar.png")
    argv, _ = _writers(work)[4]
    assert_bad(argv, capsys, work, ["No space left on device"])
    assert not (work / "d").exists()


def test_debug_shows_the_traceback(work):
    with pytest.raises(Exception, match="is the input file"):
        main(["--debug", *_input_is_output_cases(work)[0]])


def test_ctrl_c_swallowed_by_a_solver_still_exits_130(work, capsys, monkeypatch):
    """IPOPT (CasADi) catches Ctrl-C and reports a failed solve: still exit 130."""
    import signal

    import calibration.ballbar_fits.fit as ballbar
    from cpm_model.core.exceptions import ConvergenceError

    def solver_swallowing_ctrl_c(*args, **kwargs):
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt:
            pass
        raise ConvergenceError("IPOPT stopped with status NonIpopt_Exception_Thrown")

    monkeypatch.setattr(ballbar, "fit_ballbar", solver_swallowing_ctrl_c)
    argv, _ = _writers(work)[2]
    assert_bad(argv, capsys, work, ["interrupted"], code=130)


def test_an_error_model_preset_is_not_an_input_file(work, capsys, monkeypatch):
    """`--errors all --out all`: the preset names no file, so the folder `all` is not "the
    input file all"; the run goes on to read the next input (a bad machine file here)."""
    monkeypatch.chdir(work)
    (work / "all").mkdir()
    shutil.copyfile(CORPUS / "machine_nan.toml", work / "m.toml")
    argv = ["errors", "study", "--errors", "all", "--out", "all", "--force", "--machine", "m.toml"]
    line = assert_bad(argv, capsys, work, ["m.toml: d0_mm[0]"])
    assert "input file" not in line
