"""Multi-file outputs appear whole or not at all, even when the run is killed.

Real `cpm urdf` and `cpm plan` subprocesses are SIGKILLed between two publishes
(CPM_TEST_PUBLISH_PAUSE_S makes the publisher sleep there) or at random times;
the folder must then hold the old set or the new set of the command's files,
whole, and no temporary file may survive the next run.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import cpm_model.core.guarded_files as files
from cpm_cli.main import main
from cpm_model.machines.machine_file import example_machine_path
from tests.refusals import disk_full_for

URDF_FILES = ("cpm.urdf", "cpm.yaml", "cpm.mjcf.xml")
PLAN_FILES = ("plan.csv", "plan.json")
PLAN = ["plan", "ballbar", "--n", "20", "--candidates", "200"]


def _cpm(argv, pause_s: float | None = None) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(Path(files.__file__).parents[1])}
    env.pop(files._PAUSE_ENV, None)
    if pause_s is not None:
        env[files._PAUSE_ENV] = str(pause_s)
    return subprocess.Popen(
        [sys.executable, "-m", "cpm_cli", *argv],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def _run(argv) -> None:
    """An undisturbed run, in this process (the killed ones are subprocesses)."""
    assert main(argv) == 0


def _kill_when(proc: subprocess.Popen, ready, timeout_s: float = 60.0) -> None:
    """SIGKILL `proc` as soon as ready() holds; the test fails if it never does."""
    deadline = time.monotonic() + timeout_s
    while not ready():
        assert proc.poll() is None, proc.communicate()[1].decode()
        assert time.monotonic() < deadline, "the run never reached the kill point"
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)  # reaped: its pid is dead for the cleaner


def _contents(folder: Path, names) -> dict[str, bytes]:
    return {n: (folder / n).read_bytes() for n in names if (folder / n).exists()}


def _temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob(".cpm-tmp-*"))


def _reference_set(tmp_path: Path, argv, names, label: str) -> dict[str, bytes]:
    """The files a finished run of argv writes (into a folder of their own)."""
    folder = tmp_path / f"reference-{label}"
    _run([*argv, "--out", str(folder)])
    return _contents(folder, names)


# ------------------------------------------------------------------ real commands, killed
def test_a_urdf_run_killed_between_two_publishes_is_rolled_back(tmp_path):
    """--force over an existing set: killed after the first file is replaced; the next
    cleaning of the folder restores the old set, whole."""
    long = ["urdf", "--machine", str(example_machine_path("long_strokes"))]
    old = _reference_set(tmp_path, ["urdf"], URDF_FILES, "old")
    new = _reference_set(tmp_path, long, URDF_FILES, "new")
    assert all(old[n] != new[n] for n in ("cpm.urdf", "cpm.mjcf.xml"))
    out = tmp_path / "out"
    _run(["urdf", "--out", str(out)])
    proc = _cpm([*long, "--out", str(out), "--force"], pause_s=60)
    _kill_when(proc, lambda: (out / "cpm.urdf").read_bytes() == new["cpm.urdf"])
    killed = _contents(out, URDF_FILES)
    assert killed != old and killed != new  # between the publishes: the folder is mixed
    assert _temporaries(out)  # ... and the killed run's journal says how to undo it
    assert files.clean_stale_temporaries(out)
    assert _contents(out, URDF_FILES) == old
    assert _temporaries(out) == []


def test_the_next_run_into_the_folder_of_a_killed_plan_finishes_whole(tmp_path):
    """plan into an existing folder (no --force): killed after plan.csv is published; the
    next run into the folder rolls it back, then writes its own set whole."""
    out = tmp_path / "poses"
    out.mkdir()
    (out / "notes.txt").write_text("the user's own file\n")
    proc = _cpm([*PLAN, "--out", str(out / "plan.csv")], pause_s=60)
    _kill_when(proc, lambda: (out / "plan.csv").exists())
    assert not (out / "plan.json").exists()
    _run([*PLAN, "--out", str(out / "plan.csv")])  # no --force: the killed csv is gone
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "plan.csv", "plan.json"]
    assert (out / "notes.txt").read_text() == "the user's own file\n"
    assert _temporaries(out) == []
    _run([*PLAN, "--out", str(tmp_path / "ref" / "plan.csv")])  # an undisturbed run
    assert (out / "plan.csv").read_bytes() == (tmp_path / "ref" / "plan.csv").read_bytes()


def test_a_urdf_run_killed_while_writing_a_new_folder_leaves_no_folder(tmp_path):
    """A new folder: the files are staged in a hidden folder beside it; killed after the
    first file, the target does not exist and the next run cleans the staging folder."""
    target = tmp_path / "new" / "urdf"
    proc = _cpm(["urdf", "--out", str(target)], pause_s=60)

    def staged_one():
        return any(p.name == "cpm.urdf" for p in tmp_path.glob(".cpm-tmp-*.d/new/urdf/*"))

    _kill_when(proc, staged_one)
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == []
    assert _temporaries(tmp_path)
    _run(["urdf", "--out", str(target)])
    assert sorted(p.name for p in target.iterdir()) == sorted(URDF_FILES)
    assert _temporaries(tmp_path) == []


@pytest.mark.slow
def test_urdf_runs_killed_at_random_times_leave_a_whole_set(tmp_path):
    """Runs killed at random times (up to 1.3 x the duration of an undisturbed run of the
    same command, timed in the same round): a new folder is absent or whole; a forced
    rewrite holds the old set or the new set after cleaning. At least 8 runs, until kills
    on both sides of the commit were seen (<= 24)."""
    long = ["urdf", "--machine", str(example_machine_path("long_strokes"))]
    old = _reference_set(tmp_path, ["urdf"], URDF_FILES, "old")
    new = _reference_set(tmp_path, long, URDF_FILES, "new")
    rng = random.Random(21)
    outcomes = []
    for k in range(24):
        _run(["urdf", "--out", str(tmp_path / f"forced{k}")])  # the old set
        start = time.monotonic()  # an undisturbed run of the killed command: the scale
        proc = _cpm([*long, "--out", str(tmp_path / f"timed{k}")])
        assert proc.wait(timeout=120) == 0
        duration = time.monotonic() - start
        fresh = tmp_path / f"fresh{k}" / "d"
        proc = _cpm([*long, "--out", str(fresh)])
        time.sleep(rng.uniform(0.0, 1.3 * duration))
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        if fresh.parent.exists():
            assert _contents(fresh, URDF_FILES) == new
        files.clean_stale_temporaries(tmp_path)
        assert _temporaries(tmp_path) == []

        forced = tmp_path / f"forced{k}"
        proc = _cpm([*long, "--out", str(forced), "--force"])
        time.sleep(rng.uniform(0.0, 1.3 * duration))
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        files.clean_stale_temporaries(forced)
        got = _contents(forced, URDF_FILES)
        assert got in (old, new)
        outcomes.append("new" if got == new else "old")
        assert _temporaries(forced) == []
        if k >= 7 and set(outcomes) == {"old", "new"}:
            break
    assert set(outcomes) == {"old", "new"}, outcomes  # kills on both sides of the commit


# ------------------------------------------------------------------ the cleaner itself
def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_only_temporaries_of_dead_runs_of_this_user_on_this_host_are_cleaned(tmp_path):
    dead, live = _dead_pid(), os.getpid()
    names = {
        "dead": f".cpm-tmp-{files._HOST}-{dead}-{'a' * 12}.x.tmp",
        "dead folder": f".cpm-tmp-{files._HOST}-{dead}-{'b' * 12}.d",
        "live": f".cpm-tmp-{files._HOST}-{live}-{'c' * 12}.x.tmp",
        "other host": f".cpm-tmp-{'0' * 8 if files._HOST != '0' * 8 else '1' * 8}-{dead}-"
        f"{'d' * 12}.x.tmp",
        "user file": ".cpm-tmp-notes.txt",
    }
    for label, name in names.items():
        if label == "dead folder":
            (tmp_path / name / "sub").mkdir(parents=True)
            (tmp_path / name / "sub" / "cpm.urdf").write_text("partial")
        else:
            (tmp_path / name).write_text("x")
    removed = files.clean_stale_temporaries(tmp_path)
    assert sorted(removed) == sorted([names["dead"], names["dead folder"]])
    left = {p.name for p in tmp_path.iterdir()}
    assert left == {names["live"], names["other host"], names["user file"]}


def test_a_killed_run_without_a_journal_published_nothing_and_is_removed(tmp_path):
    """Staged files without a journal: the run died before its first publish."""
    (tmp_path / "a.txt").write_text("old a\n")
    base = f".cpm-tmp-{files._HOST}-{_dead_pid()}-{'e' * 12}"
    (tmp_path / f"{base}.a.txt.tmp").write_text("new a\n")
    (tmp_path / f"{base}.part").write_text('{"entries": [')  # killed mid-journal
    files.clean_stale_temporaries(tmp_path)
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {"a.txt": "old a\n"}


def test_single_file_writes_clean_the_temporaries_of_killed_runs(tmp_path):
    stale = tmp_path / f".cpm-tmp-{files._HOST}-{_dead_pid()}-{'f' * 12}.fit.json.tmp"
    stale.write_bytes(b"")  # a killed run's 0-byte temporary
    files.atomic_write_text(tmp_path / "fit.json", "{}\n")
    assert {p.name for p in tmp_path.iterdir()} == {"fit.json"}


def test_a_failed_write_into_a_new_folder_leaves_no_folder_and_no_temporary(tmp_path, monkeypatch):
    disk_full_for(monkeypatch, "_stage", "b.txt")
    with pytest.raises(files.InputError, match="No space left on device"):
        files.write_files(tmp_path / "x" / "y", {"a.txt": "a\n", "b.txt": "b\n"})
    assert list(tmp_path.iterdir()) == []


def test_a_new_folder_gets_the_umask_modes(tmp_path):
    old = os.umask(0o027)
    try:
        files.write_files(tmp_path / "x" / "y", {"a.txt": "a\n"})
    finally:
        os.umask(old)
    assert (tmp_path / "x").stat().st_mode & 0o777 == 0o750
    assert (tmp_path / "x" / "y").stat().st_mode & 0o777 == 0o750
    assert (tmp_path / "x" / "y" / "a.txt").stat().st_mode & 0o777 == 0o640
