"""cpm_model.core.guarded_files against real file-system behaviour (in tmp_path).

Symbolic link loops and dangling links as inputs and outputs, trailing slashes,
unwritable folders found before the work, FIFOs and devices as inputs, the input
size cap, no-clobber publishing under a race between processes, all-or-nothing
multi-file writes, and the shortening of echoed values.
"""

from __future__ import annotations

import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import cpm_model.core.guarded_files as files
from cpm_model.core.exceptions import InputError
from tests.refusals import disk_full_for

from .test_cli_corpus import CORPUS, _snapshot, assert_bad


@pytest.fixture
def no_hang():
    """Fail (instead of blocking the suite) if a call waits more than 10 s."""

    def _timeout(signum, frame):
        raise TimeoutError("blocked for 10 s")

    previous = signal.signal(signal.SIGALRM, _timeout)
    signal.alarm(10)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


# ------------------------------------------------------------ shortening echoed values
def test_shorten_keeps_short_text_and_cuts_long_text_to_about_80_characters():
    assert files.shorten("abc") == "abc"
    assert files.shorten("a\n  b\tc") == "a b c"
    digits = "7" * 1_000_000
    short = files.shorten(digits)
    assert len(short) <= 80
    assert short.startswith("7777777") and short.endswith("... (1000000 characters)")
    assert len(files.shorten("x" * 120_000, limit=40)) <= 40


# ------------------------------------------------------------ symbolic link loops
@pytest.fixture
def loop(tmp_path) -> Path:
    """tmp_path/l.json -> l.json (ln -s l.json l.json)."""
    path = tmp_path / "l.json"
    path.symlink_to("l.json")
    return path


def test_a_link_loop_as_input_is_one_input_error(loop):
    with pytest.raises(InputError, match=f"^{loop}: cannot read \\(symbolic link loop\\)$"):
        files.read_input_text(loop, "a JSON parameter file")
    with pytest.raises(InputError, match="symbolic link loop"):
        files.read_input_text(loop / "x.json", "a JSON parameter file")


def test_a_link_loop_as_output_is_refused_without_force_and_kept(loop):
    for call in (
        lambda: files.check_output_path(loop),
        lambda: files.atomic_write_text(loop, "{}"),
        lambda: files.check_outputs_writable([loop]),
    ):
        with pytest.raises(InputError, match=f"^{loop}: is a symbolic link loop; pass --force"):
            call()
    assert os.readlink(loop) == "l.json"
    with pytest.raises(InputError, match="symbolic link loop"):
        files.check_output_path(loop / "fit.json", force=True)
    with pytest.raises(InputError, match="symbolic link loop"):
        files.write_files(loop, {"a.txt": "a"}, force=True)


def test_link_loops_in_the_not_an_input_check_never_raise_runtime_error(loop, tmp_path):
    other = tmp_path / "m.json"
    other.symlink_to("n.json")
    (tmp_path / "n.json").symlink_to("m.json")
    files.check_not_inputs([loop, other / "x"], [other, tmp_path / "missing.json"])
    with pytest.raises(InputError, match="is the input file"):
        files.check_not_inputs([loop], [tmp_path / "l.json"])


@pytest.mark.parametrize(
    "argv",
    [
        ["calibrate", "ballbar", "{loop}", "--out", "{w}/fit.json"],
        ["calibrate", "position", "{loop}", "--out", "{w}/fit.json"],
        ["calibrate", "ballbar", "{w}/bb.csv", "--out", "{loop}"],
        ["simulate", "ballbar", "--truth", "{loop}", "--out", "{w}/bb2.csv"],
        ["codegen", "--params", "{loop}", "--out", "{w}/c"],
        ["codegen", "--params", "{w}/p.json", "--out", "{loop}"],
        ["export", "--params", "{loop}", "--format", "mjcf", "--out", "{w}/r.xml"],
        ["export", "--params", "{w}/p.json", "--format", "mjcf", "--out", "{loop}.xml"],
        ["circle-test", "--truth", "{w}/p.json", "--out", "{loop}"],
    ],
    ids=lambda argv: "-".join(a for a in argv[:2] if not a.startswith("{")),
)
def test_link_loops_through_the_cli_are_one_line(tmp_path, capsys, argv):
    shutil.copyfile(CORPUS / "bb_good.csv", tmp_path / "bb.csv")
    shutil.copyfile(CORPUS / "params_good.json", tmp_path / "p.json")
    loop = tmp_path / "l.json"
    loop.symlink_to("l.json")
    (tmp_path / "l.json.xml").symlink_to("l.json.xml")
    argv = [a.replace("{loop}", str(loop)).replace("{w}", str(tmp_path)) for a in argv]
    assert_bad(argv, capsys, tmp_path, [str(loop), "symbolic link loop"])


# ------------------------------------------------------------ dangling links, trailing slash
def test_a_dangling_link_is_not_replaced_without_force(tmp_path):
    link = tmp_path / "fit.json"
    link.symlink_to("elsewhere/target.json")
    for call in (
        lambda: files.atomic_write_text(link, "{}"),
        lambda: files.write_files(tmp_path, {"fit.json": "{}"}),
    ):
        with pytest.raises(InputError, match="is a dangling symbolic link .*pass --force"):
            call()
    assert os.readlink(link) == "elsewhere/target.json"
    files.atomic_write_text(link, "{}\n", force=True)  # --force replaces the link itself
    assert not link.is_symlink() and link.read_text() == "{}\n"
    assert not (tmp_path / "elsewhere").exists()


def test_a_dangling_link_as_input_says_file_not_found(tmp_path):
    link = tmp_path / "bb.csv"
    link.symlink_to("gone.csv")
    with pytest.raises(InputError, match="bb.csv: file not found .dangling symbolic link to"):
        files.read_input_text(link, "a UTF-8 CSV text file")


def test_a_trailing_slash_names_a_folder_and_writes_nothing(tmp_path, capsys):
    before = _snapshot(tmp_path)
    with pytest.raises(InputError, match=r"fit.json/: ends with '/'"):
        files.atomic_write_text(f"{tmp_path}/fit.json/", "{}")
    assert _snapshot(tmp_path) == before
    shutil.copyfile(CORPUS / "pos_good.csv", tmp_path / "pos.csv")
    argv = ["calibrate", "position", f"{tmp_path}/pos.csv", "--out", f"{tmp_path}/fit.json/"]
    assert_bad(argv, capsys, tmp_path, ["fit.json/", "ends with '/'"])
    assert not (tmp_path / "fit.json").exists()


# ------------------------------------------------------------ pre-flight of the outputs
def test_the_pre_flight_refuses_every_output_that_is_an_input_even_derived_ones(tmp_path):
    """As `plan ballbar --truth p.json --out p.csv` would: POSES.csv and its report p.json."""
    truth = tmp_path / "p.json"
    shutil.copyfile(CORPUS / "params_good.json", truth)
    figure = tmp_path / "p_sigma.png"
    figure.symlink_to(truth)
    csv = tmp_path / "p.csv"
    for outputs in ([csv, csv.with_suffix(".json")], [csv, tmp_path / "p_poses.png", figure]):
        with pytest.raises(InputError, match="is the input file .*even with --force"):
            files.check_outputs_writable(outputs, force=True, inputs=[truth, None])
    assert truth.read_bytes() == (CORPUS / "params_good.json").read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.json", "p_sigma.png"]


def test_the_pre_flight_passes_good_outputs_and_leaves_nothing(tmp_path):
    before = _snapshot(tmp_path)
    got = files.check_outputs_writable(
        [str(tmp_path / "a.csv"), tmp_path / "new" / "deeper" / "b.json"], make_dirs=True
    )
    assert got == [tmp_path / "a.csv", tmp_path / "new" / "deeper" / "b.json"]
    assert _snapshot(tmp_path) == before
    with pytest.raises(InputError, match="folder .*new does not exist"):
        files.check_outputs_writable([tmp_path / "new" / "b.json"])
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="file is a file, expected an output folder"):
        files.check_outputs_writable([tmp_path / "file" / "b.json"], make_dirs=True)


_READ_ONLY_CHECK = """
import sys
import cpm_model.core.guarded_files as files
from cpm_model.core.exceptions import InputError
try:
    files.check_outputs_writable([sys.argv[1] + "/fit.json"])
except InputError as exc:
    print(exc)
"""


def test_the_pre_flight_finds_a_read_only_folder(tmp_path):
    """Root ignores permission bits: root mounts a read-only tmpfs in a user namespace."""
    folder = tmp_path / "ro"
    folder.mkdir()
    script = textwrap.dedent(_READ_ONLY_CHECK)
    env = {**os.environ, "PYTHONPATH": str(Path(files.__file__).parents[1])}
    if os.geteuid() != 0:
        folder.chmod(0o555)
        argv = [sys.executable, "-c", script, str(folder)]
    elif shutil.which("unshare") and shutil.which("mount"):
        shell = f'mount -t tmpfs -o ro tmpfs "$1" && exec {sys.executable} -c "$2" "$1"'
        argv = ["unshare", "-rm", "sh", "-c", shell, "sh", str(folder), script]
    else:
        pytest.skip("running as root without unshare/mount: no read-only folder to test")
    result = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=60)
    folder.chmod(0o755)
    if os.geteuid() == 0 and result.returncode != 0 and "mount" in result.stderr:
        pytest.skip(f"cannot mount a read-only tmpfs here: {result.stderr.strip()}")
    assert result.returncode == 0, result.stderr
    message = result.stdout.strip()
    assert message.startswith(f"{folder}/fit.json: cannot write in folder {folder} (")
    assert "Read-only file system" in message or "Permission denied" in message
    assert list(folder.iterdir()) == []


# ------------------------------------------------------------ inputs: only regular files
def test_a_fifo_input_is_refused_without_blocking(tmp_path, capsys, no_hang):
    fifo = tmp_path / "bb.csv"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match=r"bb.csv: is a FIFO \(named pipe\), not a regular file"):
        files.read_input_text(fifo, "a UTF-8 CSV text file")
    argv = ["calibrate", "ballbar", str(fifo), "--out", str(tmp_path / "fit.json")]
    assert_bad(argv, capsys, tmp_path, [str(fifo), "FIFO"])


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/null", "/dev/urandom"])
def test_a_device_input_is_refused(tmp_path, capsys, no_hang, device):
    with pytest.raises(InputError, match=f"^{device}: is a character device, not a regular"):
        files.read_input_bytes(device, "a JSON parameter file")
    argv = ["calibrate", "ballbar", device, "--out", str(tmp_path / "fit.json")]
    assert_bad(argv, capsys, tmp_path, [device, "character device"])


def test_a_directory_input_is_refused(tmp_path):
    with pytest.raises(InputError, match="is a directory, expected a JSON parameter file"):
        files.read_input_text(tmp_path, "a JSON parameter file")


def test_inputs_above_the_size_cap_are_refused_before_reading(tmp_path, tmp_path_factory, capsys):
    # the input beside the output folder: assert_bad's snapshot of that folder would read
    # its 256 MiB twice (~0.9 s); it stays a hole, so nothing was written into it
    big = tmp_path_factory.mktemp("input") / "big.csv"
    with big.open("wb") as fh:  # sparse: no disk space used
        fh.truncate(files.MAX_INPUT_BYTES + 1)
    with pytest.raises(InputError, match=r"big.csv: larger than the 256 MiB limit for input"):
        files.read_input_text(big, "a UTF-8 CSV text file")
    argv = ["calibrate", "ballbar", str(big), "--out", str(tmp_path / "fit.json")]
    sparse = big.stat()
    assert_bad(argv, capsys, tmp_path, [str(big), "256 MiB limit"])
    after = big.stat()
    assert (after.st_size, after.st_blocks, after.st_mtime_ns) == (
        sparse.st_size,
        sparse.st_blocks,
        sparse.st_mtime_ns,
    )
    assert sorted(p.name for p in big.parent.iterdir()) == ["big.csv"]
    exact = tmp_path / "ten.txt"
    exact.write_bytes(b"0123456789")
    assert files.read_input_text(exact, "text", limit=10) == "0123456789"
    with pytest.raises(InputError, match="limit for input files"):
        files.read_input_text(exact, "text", limit=9)


# ------------------------------------------------------------ racing writers
def _racer(path, k, barrier, results, multi, use_link):
    """Write `path` without force after every racer has passed the existence check."""
    real_stage = files._stage

    def stage_then_wait(target, text, mode):
        tmp = real_stage(target, text, mode)
        if target.name == Path(path).name:
            barrier.wait(timeout=30)  # every racer has checked and staged: now publish
        return tmp

    files._stage = stage_then_wait
    if not use_link:
        files._RENAMEAT2 = None
    text = f"writer {k}\n" + f"{k}" * 200_000 + "\n"
    try:
        if multi:
            files.write_files(Path(path).parent, {"a.txt": text, Path(path).name: text})
        else:
            files.atomic_write_text(path, text)
        results.put((k, "won"))
    except InputError as exc:
        results.put((k, str(exc)))


@pytest.mark.parametrize("multi", [False, True], ids=["one-file", "multi-file"])
@pytest.mark.parametrize("use_link", [True, False], ids=["renameat2", "link"])
def test_of_racing_writers_of_one_new_output_exactly_one_wins(tmp_path, multi, use_link):
    ctx = multiprocessing.get_context("fork")
    n = 6
    barrier = ctx.Barrier(n)
    results = ctx.Queue()
    path = tmp_path / "out" / "race.csv"
    path.parent.mkdir()
    procs = [
        ctx.Process(target=_racer, args=(str(path), k, barrier, results, multi, use_link))
        for k in range(n)
    ]
    for p in procs:
        p.start()
    got = dict(results.get(timeout=60) for _ in procs)
    for p in procs:
        p.join(timeout=60)
    winners = [k for k, outcome in got.items() if outcome == "won"]
    assert len(winners) == 1, got
    (winner,) = winners
    for k, outcome in got.items():
        if k != winner:
            assert outcome.endswith(
                "exists (written meanwhile by another program); pass --force to overwrite it"
            )
    text = path.read_text()
    assert text == f"writer {winner}\n" + f"{winner}" * 200_000 + "\n"
    expected = {"race.csv", "a.txt"} if multi else {"race.csv"}
    assert {p.name for p in path.parent.iterdir()} == expected  # no temporary files left
    if multi:
        assert (path.parent / "a.txt").read_text() == text


# ------------------------------------------------------------ all-or-nothing multi-file writes
def test_a_failed_forced_multi_file_write_restores_the_replaced_files(tmp_path, monkeypatch):
    (tmp_path / "a.txt").write_text("old a\n")
    (tmp_path / "b.txt").write_text("old b\n")
    disk_full_for(monkeypatch, "_publish", "c.txt")
    texts = {"a.txt": "new a\n", "b.txt": "new b\n", "c.txt": "new c\n"}
    with pytest.raises(InputError, match="cannot write output files .No space left on device"):
        files.write_files(tmp_path, texts, force=True)
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {
        "a.txt": "old a\n",
        "b.txt": "old b\n",
    }
    monkeypatch.undo()
    files.write_files(tmp_path, texts, force=True)
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == texts


@pytest.mark.parametrize("folder", ["existing", "new"])
def test_a_multi_file_write_that_loses_a_race_removes_what_it_published(
    tmp_path, monkeypatch, folder
):
    """Another program writes b.txt while the files are published: into the existing
    folder, or (new folder) it creates the folder with b.txt just before the rename."""
    real = files._publish
    if folder == "existing":
        (tmp_path / "d").mkdir()

    def other_program_writes_b_first(tmp, path, force):
        if path.name == "b.txt" and folder == "existing":
            path.write_text("the other program's b\n")
        if path.name == "d":
            path.mkdir()
            (path / "b.txt").write_text("the other program's b\n")
        return real(tmp, path, force)

    monkeypatch.setattr(files, "_publish", other_program_writes_b_first)
    with pytest.raises(InputError, match="b.txt: exists .written meanwhile"):
        files.write_files(tmp_path / "d", {"a.txt": "a\n", "b.txt": "b\n", "c.txt": "c\n"})
    assert {p.name: p.read_text() for p in (tmp_path / "d").iterdir()} == {
        "b.txt": "the other program's b\n"
    }


# ------------------------------------------------------------ echoed values are short
@pytest.mark.parametrize("digits", [10_000, 1_000_000])
def test_a_huge_number_in_a_csv_is_echoed_shortened(tmp_path, capsys, digits):
    """bb_huge_number.csv: a 10,000-digit length (overflows to inf); also 1,000,000 digits."""
    meas = tmp_path / "bb.csv"
    text = (CORPUS / "bb_huge_number.csv").read_text()
    meas.write_text(text.replace("9" * 10_000, "9" * digits))
    argv = ["calibrate", "ballbar", str(meas), "--out", str(tmp_path / "fit.json")]
    line = assert_bad(argv, capsys, tmp_path, [str(meas), "line 2", "column length_mm"])
    assert f"({digits + 2} characters)" in line and "expected a finite number" in line
    assert len(line) < 200 + len(str(meas))
