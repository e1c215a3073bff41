"""The generated LinuxCNC kinematics module, built with halcompile and run in LinuxCNC 2.9.

Ground truth is cpm's numpy kinematics of the same parameter set (a linear solve for
the forward, eq. 7 for the inverse; the module holds CasADi's closed form):

- outside LinuxCNC, the built module is called through a small C harness on poses
  inside and beyond the stroke box, and on invalid inputs (NaN, ±inf, overflow);
- inside LinuxCNC (the module of a ball-bar fit of cpm's simulated campaign, the
  headless sim configuration written beside the module, run as an
  unprivileged user because rtapi_app refuses root), MDI moves over a grid and along
  the circle-test path (G2 arcs, radius 150 mm, XY), joint-mode moves, and moves just
  inside and just outside each stroke end; the joint and world positions read back
  from LinuxCNC's status channel are compared with cpm's inverse and forward.

Those tests are marked `linuxcnc`; they need LinuxCNC 2.9 (`.ci/install-linuxcnc`:
Debian packages linuxcnc-uspace and linuxcnc-uspace-dev, and the user that runs it)
and root (halcompile --install into LinuxCNC's module folder, su to that user), and
are skipped, with the missing binary named, where LinuxCNC is not installed. The
CLI contract tests at the end need neither.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import pwd
import re
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from analysis.circle_tests.simulation import CircleSpec
from analysis.deployment.linuxcnc import (
    SIM_HOME_FRACTION,
    component_files,
    sim_limits_mm,
    write_linuxcnc_component,
)
from calibration.ballbar_fits.fit import fit_ballbar
from calibration.campaigns.simulation import simulate_ballbar
from cpm_cli.main import main
from cpm_model.core.exceptions import InputError
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, STROKES_MM, default_truth
from cpm_model.machines.param_files import load_params, model_of, save_params
from tests.helpers import BUILTIN, random_plane

TOL_MM = 1e-6
"""LinuxCNC vs cpm, joints and world positions [mm]."""

HARNESS_TOL_MM = 1e-9
"""Module called directly vs cpm numpy [mm] (both double precision; ~1e-13 seen)."""

LIMIT_MARGIN_MM = 1e-3
"""Limit moves end this far inside or outside a stroke end [mm]."""

PORT = 5007
"""linuxcncrsh's port (its default); the test shuts LinuxCNC down through it."""

TOOLS = ("halcompile", "halcmd", "linuxcnc", "linuxcncrsh", "gcc", "su")
LINUXCNC_PYTHON = "/usr/bin/python3"
USER = os.environ.get("CPM_LINUXCNC_USER", "cnc")
HERE = Path(__file__).parent
START_TIMEOUT_S = 60.0
DRIVER_TIMEOUT_S = 150.0
STOP_TIMEOUT_S = 30.0


def _require_linuxcnc() -> Path:
    """LinuxCNC's include folder; skip if LinuxCNC is absent, fail if it cannot be run."""
    for tool in TOOLS:
        if shutil.which(tool) is None:
            pytest.skip(f"LinuxCNC test: `{tool}` not found (install: sudo .ci/install-linuxcnc)")
    probe = subprocess.run(
        [LINUXCNC_PYTHON, "-c", "import linuxcnc"], capture_output=True, text=True, timeout=30
    )
    if probe.returncode != 0:
        pytest.skip(f"LinuxCNC test: {LINUXCNC_PYTHON} has no `linuxcnc` module")
    include = Path(shutil.which("halcompile")).resolve().parent.parent / "include" / "linuxcnc"
    if not (include / "kinematics.h").is_file():
        pytest.skip(f"LinuxCNC test: {include / 'kinematics.h'} not found (linuxcnc-uspace-dev)")
    if os.geteuid() != 0:
        pytest.fail("LinuxCNC test: run as root (halcompile --install, then su to the user)")
    try:
        pwd.getpwnam(USER)
    except KeyError:
        pytest.fail(f"LinuxCNC test: user {USER!r} missing (create it: .ci/install-linuxcnc)")
    return include


def _workdir() -> Path:
    """A fresh folder the LinuxCNC user can read and write."""
    path = Path(tempfile.mkdtemp(prefix="cpm_linuxcnc_"))
    entry = pwd.getpwnam(USER)
    os.chown(path, entry.pw_uid, entry.pw_gid)
    path.chmod(0o755)
    return path


def _chown_tree(path: Path) -> None:
    entry = pwd.getpwnam(USER)
    for item in [path, *path.rglob("*")]:
        os.chown(item, entry.pw_uid, entry.pw_gid)


def _run(args, cwd, timeout=120.0) -> str:
    result = subprocess.run(
        args, cwd=cwd, capture_output=True, text=True, timeout=timeout, check=False
    )
    if result.returncode != 0:
        raise AssertionError(f"{' '.join(map(str, args))} failed:\n{result.stdout}{result.stderr}")
    return result.stdout


def _compile_harness(include: Path, folder: Path) -> Path:
    exe = folder / "linuxcnc_harness"
    _run(
        ["gcc", "-O2", f"-I{include}", str(HERE / "linuxcnc_harness.c"), "-o", str(exe), "-ldl"],
        folder,
    )
    return exe


def _evaluate(harness: Path, module: Path, records: list[tuple[str, np.ndarray]]) -> np.ndarray:
    """[rc, o1, o2, o3] per record ('f' joints or 'i' pose)."""
    text = "".join(
        f"{kind} {' '.join(repr(float(v)) for v in values)}\n" for kind, values in records
    )
    out = subprocess.run(
        [str(harness), str(module), "eval"],
        input=text,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    return np.array([[float(v) for v in line.split()] for line in out.splitlines()])


# --- the module called directly ---------------------------------------------------


@pytest.fixture(scope="module")
def include_dir():
    return _require_linuxcnc()


@pytest.mark.linuxcnc
@pytest.mark.parametrize("which", ["reduced", "plane"])
def test_module_matches_cpm_and_refuses_invalid_inputs(include_dir, which, tmp_path):
    params = default_truth() if which == "reduced" else random_plane(np.random.default_rng(15))
    model = model_of(params)
    write_linuxcnc_component(params, tmp_path, name="cpmkins", strokes_mm=STROKES_MM)
    _run(["halcompile", "--compile", "cpmkins.comp"], tmp_path)
    module = tmp_path / "cpmkins.so"
    harness = _compile_harness(include_dir, tmp_path)
    assert _run([str(harness), str(module), "type"], tmp_path).strip() == "4"  # KINEMATICS_BOTH

    rng = np.random.default_rng(7)
    strokes = np.array(STROKES_MM)
    d = rng.uniform(-0.5, 1.5, (200, 3)) * strokes  # inside and beyond the stroke
    p = model.forward(rng.uniform(-0.5, 1.5, (200, 3)) * strokes)
    got = _evaluate(harness, module, [("f", row) for row in d] + [("i", row) for row in p])
    assert np.all(got[:, 0] == 0)
    np.testing.assert_allclose(got[:200, 1:], model.forward(d), rtol=0, atol=HARNESS_TOL_MM)
    np.testing.assert_allclose(got[200:, 1:], model.inverse(p), rtol=0, atol=HARNESS_TOL_MM)

    big = np.finfo(float).max
    bad = []
    for value in (np.nan, np.inf, -np.inf):
        for k in range(3):
            joints = np.array([200.0, 200.0, 150.0])
            pose = model.forward(joints)
            joints[k] = pose[k] = value
            bad += [("f", joints), ("i", pose)]
    bad += [("f", np.full(3, big)), ("i", np.full(3, big))]  # overflow to inf
    got = _evaluate(harness, module, bad)
    assert np.all(got[:, 0] == -1), got
    assert np.all(got[:, 1:] == 12345.0), "outputs must stay untouched on failure"


@pytest.mark.linuxcnc
def test_inverse_call_time(include_dir, tmp_path):
    """One kinematicsInverse call of the built module, well inside a 1 ms servo period."""
    write_linuxcnc_component(default_truth(), tmp_path, name="cpmkins", strokes_mm=STROKES_MM)
    _run(["halcompile", "--compile", "cpmkins.comp"], tmp_path)
    harness = _compile_harness(include_dir, tmp_path)
    runs = [
        float(_run([str(harness), str(tmp_path / "cpmkins.so"), "time", "2000000"], tmp_path))
        for _ in range(3)
    ]
    print(f"kinematicsInverse: {min(runs):.1f} ns a call (best of 3 x 2e6 calls)")
    assert min(runs) < 10_000.0  # 1 % of the sample configuration's 1 ms servo period


# --- LinuxCNC running the module ----------------------------------------------------


def start_linuxcnc(cwd: Path, ini: Path, log) -> subprocess.Popen:
    """LinuxCNC on `ini` as USER from `cwd`, output to the open file `log`, returned once
    linuxcncrsh answers (AssertionError with the log's tail if it does not start)."""
    if _port_open():
        pytest.fail(f"port {PORT} is in use: another LinuxCNC (linuxcncrsh) is running")
    proc = subprocess.Popen(
        ["su", USER, "-c", f"cd {cwd} && exec linuxcnc {ini}"],
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    end = time.monotonic() + START_TIMEOUT_S
    while not _port_open():
        if proc.poll() is not None or time.monotonic() > end:
            log.flush()
            text = Path(log.name).read_text(encoding="utf-8")[-3000:]
            raise AssertionError(f"LinuxCNC did not start:\n{text}")
        time.sleep(0.5)
    return proc


LOCK_PATH = Path(tempfile.gettempdir()) / "cpm-linuxcnc-tests.lock"
"""The lock every LinuxCNC test module holds while it runs (`linuxcnc_exclusive`)."""


@contextlib.contextmanager
def linuxcnc_exclusive():
    """One LinuxCNC test module at a time, across pytest-xdist workers: they share the
    linuxcncrsh port and LinuxCNC's module folder (an exclusive lock on `LOCK_PATH`)."""
    with open(LOCK_PATH, "a", encoding="utf-8") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


@pytest.fixture(scope="module", autouse=True)
def one_linuxcnc_module_at_a_time(request):
    """Autouse in every LinuxCNC test module (imported there): holds `linuxcnc_exclusive`
    while the module runs a `linuxcnc` test. A run of only its tests that need no
    LinuxCNC (the default run) takes no lock: it does not wait for another session's
    LinuxCNC run, which holds the lock for minutes."""
    module = request.module
    if any(
        item.module is module and item.get_closest_marker("linuxcnc") is not None
        for item in request.session.items
    ):
        with linuxcnc_exclusive():
            yield
    else:
        yield


def _port_open() -> bool:
    try:
        with socket.create_connection(("127.0.0.1", PORT), timeout=1.0):
            return True
    except OSError:
        return False


def _shutdown_via_linuxcncrsh() -> None:
    """Ask linuxcncrsh to shut LinuxCNC down (the linuxcnc script then cleans up)."""
    try:
        with socket.create_connection(("127.0.0.1", PORT), timeout=5.0) as sock:
            for line in ("hello EMC cpm-test 1.0", "set enable EMCTOO", "shutdown"):
                sock.sendall((line + "\r\n").encode())
                time.sleep(0.2)
    except OSError:
        pass


def _pids_with(marker: str) -> list[int]:
    """Processes whose command line contains `marker` (the unique run folder)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if marker in cmdline:
                pids.append(int(entry.name))
    return pids


def _stop(proc: subprocess.Popen, marker: str) -> None:
    """Stop the LinuxCNC run started by this test, and only it, within bounded time."""
    if proc.poll() is None:
        _shutdown_via_linuxcncrsh()
        try:
            proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGTERM)  # the linuxcnc script traps it and cleans up
            try:
                proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(10)
    leftovers = _pids_with(marker)
    for pid in leftovers:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    if leftovers:  # the realtime server of this run, started without the folder name
        subprocess.run(["su", USER, "-c", "halrun -U"], capture_output=True, timeout=60)


def _spec(model) -> dict:
    strokes = np.array(STROKES_MM)
    home = SIM_HOME_FRACTION * strokes
    grid_d = (
        np.array([[a, b, c] for a in (0.1, 0.5, 0.9) for b in (0.1, 0.9) for c in (0.1, 0.9)])
        * strokes
    )
    circle = CircleSpec(
        points=16, radius_mm=150.0, center_mm=BALL_CENTER_MM
    )  # cpm's circle test: radius 150 mm about q̄, XY plane
    arc = circle.points_mm(circle.angles_rad("cw"))
    limit_d, expect = [], []
    for k in range(3):
        for end, sign in ((0.0, -1.0), (strokes[k], 1.0)):
            for outside in (False, True):
                d = home.copy()
                d[k] = end + (sign if outside else -sign) * LIMIT_MARGIN_MM
                limit_d.append(d)
                expect.append((k, "positive" if sign > 0 else "negative", outside))
    return {
        "spec": {
            "world_points": model.forward(grid_d).tolist(),
            "arc_points": np.vstack([arc, arc[:1]]).tolist(),
            "arc_center": circle.center_mm[:2].tolist(),
            "arc_cw": True,
            "joint_targets": [[10.0, 390.0, 20.0], [333.3, 44.4, 222.2], [200.0, 200.0, 150.0]],
            "limit_points": model.forward(np.array(limit_d)).tolist(),
            "feed_mm_min": 30000.0,
        },
        "home_mm": home,
        "limit_expect": expect,
    }


@pytest.fixture(scope="module")
def linuxcnc_run(include_dir):
    """Build and install the module of a calibration (a ball-bar fit of cpm's simulated
    campaign, through its parameter file), run the sample configuration, drive it."""
    name = f"cpmkt{os.getpid() % 100000}"
    work = _workdir()
    installed = None
    proc = None
    log = None
    try:
        save_params(
            fit_ballbar(
                simulate_ballbar(default_truth(), seed=0, machine=BUILTIN),
                center_mm=BALL_CENTER_MM,
                d0_mm=D0_MM,
            ).params,
            work / "fit.json",
        )
        params = load_params(work / "fit.json", machine=BUILTIN)
        model = model_of(params)
        write_linuxcnc_component(params, work, name=name, source="fit.json", strokes_mm=STROKES_MM)
        out = _run(["halcompile", "--install", f"{name}.comp"], work)
        match = re.search(rf"cp {name}\.so (\S+)", out)
        assert match, f"halcompile --install: no install folder in its output:\n{out}"
        installed = Path(match.group(1)) / f"{name}.so"
        assert installed.is_file()
        planned = _spec(model)
        (work / "spec.json").write_text(json.dumps(planned["spec"]), encoding="utf-8")
        copy_script("linuxcnc_driver.py", work)
        _chown_tree(work)
        log = open(work / "linuxcnc.log", "w", encoding="utf-8")
        proc = start_linuxcnc(work, work / component_files(name)[2], log)
        run_driver(work)
        pins = {}
        for pin in ("forward-errors", "inverse-errors"):
            pins[pin] = int(
                _run(["su", USER, "-c", f"halcmd getp {name}.{pin}"], work, timeout=30).strip()
            )
        result = json.loads((work / "result.json").read_text(encoding="utf-8"))
        yield {"model": model, "result": result, "pins": pins, **planned}
    finally:
        clean_up_run(proc, work, log, installed)


def copy_script(script: str, work: Path) -> None:
    """Copy a LinuxCNC-side script of this folder into `work`, with linuxcnc_session.py,
    which it imports (LinuxCNC's python3 finds it in the script's folder)."""
    for name in (script, "linuxcnc_session.py"):
        shutil.copy(HERE / name, work / name)


def run_driver(work: Path) -> None:
    """Run the copied linuxcnc_driver.py on spec.json as USER in `work` (it writes
    result.json)."""
    drive = subprocess.run(
        [
            "su",
            USER,
            "-c",
            f"cd {work} && {LINUXCNC_PYTHON} linuxcnc_driver.py spec.json result.json",
        ],
        capture_output=True,
        text=True,
        timeout=DRIVER_TIMEOUT_S,
    )
    assert drive.returncode == 0, f"driver failed:\n{drive.stdout}{drive.stderr}"


def clean_up_run(proc, work: Path, log, installed: Path | None) -> None:
    """After a LinuxCNC run: stop it, close its log, remove the installed module and the
    work folder (each step only if it was reached)."""
    if proc is not None:
        _stop(proc, str(work))
    if log is not None:
        log.close()
    if installed is not None:
        installed.unlink(missing_ok=True)
    shutil.rmtree(work, ignore_errors=True)


def _records(run, tag):
    points = [p for p in run["result"]["points"] if p["tag"] == tag]
    assert points, f"no {tag} points"
    return {key: np.array([p[key] for p in points]) for key in points[0] if key != "tag"}


@pytest.mark.linuxcnc
def test_linuxcnc_uses_the_module_and_homes_to_its_forward(linuxcnc_run):
    run = linuxcnc_run
    assert run["result"]["kinematics_type"] == 4  # KINEMATICS_BOTH
    home = run["result"]["home"]
    np.testing.assert_allclose(home["joint_position"], run["home_mm"], rtol=0, atol=TOL_MM)
    np.testing.assert_allclose(
        home["actual_position"], run["model"].forward(run["home_mm"]), rtol=0, atol=TOL_MM
    )
    assert run["pins"] == {"forward-errors": 0, "inverse-errors": 0}
    assert run["result"]["messages_before_limits"] == []


@pytest.mark.linuxcnc
@pytest.mark.parametrize("tag", ["grid", "circle"])
def test_linuxcnc_joints_match_cpm_inverse(linuxcnc_run, tag):
    run, model = linuxcnc_run, linuxcnc_run["model"]
    rec = _records(run, tag)
    np.testing.assert_allclose(rec["position"], rec["target"], rtol=0, atol=TOL_MM)
    err = np.abs(rec["joint_position"] - model.inverse(rec["target"])).max()
    print(f"{tag}: {len(rec['target'])} points, max |LinuxCNC joints - cpm ik| = {err:.2e} mm")
    assert err <= TOL_MM


@pytest.mark.linuxcnc
@pytest.mark.parametrize("tag", ["grid", "circle", "joint"])
def test_linuxcnc_world_matches_cpm_forward(linuxcnc_run, tag):
    run, model = linuxcnc_run, linuxcnc_run["model"]
    rec = _records(run, tag)
    err = np.abs(rec["actual_position"] - model.forward(rec["joint_actual_position"])).max()
    print(f"{tag}: max |LinuxCNC world - cpm fk(joints)| = {err:.2e} mm")
    assert err <= TOL_MM
    if tag == "joint":  # joint-mode moves reach the requested readings
        np.testing.assert_allclose(rec["joint_position"], rec["target"], rtol=0, atol=1e-3)


@pytest.mark.linuxcnc
def test_linuxcnc_enforces_the_strokes(linuxcnc_run):
    run, model = linuxcnc_run, linuxcnc_run["model"]
    for item, (k, side, outside) in zip(run["result"]["limits"], run["limit_expect"], strict=True):
        limit_msgs = [m for m in item["messages"] if "limit" in m]
        if outside:
            assert any(f"joint {k}'s {side} limit" in m for m in limit_msgs), item["messages"]
            np.testing.assert_array_equal(
                item["after"]["joint_position"], item["before"]["joint_position"]
            )
        else:
            assert limit_msgs == [], item["messages"]
            np.testing.assert_allclose(
                item["after"]["joint_position"], model.inverse(item["target"]), atol=TOL_MM
            )


# --- the CLI and the generator's contract (no LinuxCNC needed) ---------------------


def test_cli_target_linuxcnc_writes_the_component_folder(tmp_path, capsys):
    params_file = tmp_path / "fit.json"
    save_params(default_truth(), params_file)
    out = tmp_path / "kins"
    code = main(
        ["codegen", "--target", "linuxcnc", "--params", str(params_file), "--out", str(out)]
    )
    assert code == 0
    assert capsys.readouterr().out.split() == [str(out / name) for name in component_files()]
    comp = (out / "cpmkins.comp").read_text(encoding="utf-8")
    assert comp.startswith("component cpmkins ")
    assert "KINEMATICS_BOTH" in comp and "KINS_NOT_SWITCHABLE" in comp
    ini = (out / "cpmkins_sim.ini").read_text(encoding="utf-8")
    assert "KINEMATICS = cpmkins" in ini and "JOINTS = 3" in ini
    for k, stroke in enumerate(STROKES_MM):  # the joint limits are the strokes
        section = ini.split(f"[JOINT_{k}]")[1].split("[")[0]
        assert "MIN_LIMIT = 0.0" in section and f"MAX_LIMIT = {stroke:.6f}" in section
    # existing files are refused without --force (exit code 2, one line on stderr)
    assert (
        main(["codegen", "--target", "linuxcnc", "--params", str(params_file), "--out", str(out)])
        == 2
    )
    assert "--force" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["", "CpmKins", "1kins", "cpm-kins", "k" * 32, "a/b"])
def test_component_name_is_checked(tmp_path, name):
    with pytest.raises(InputError, match="component name"):
        write_linuxcnc_component(default_truth(), tmp_path, name=name, strokes_mm=STROKES_MM)
    assert not any(tmp_path.iterdir())


def test_sim_axis_limits_bound_the_stroke_box_image():
    """Every forward image of a stroke-box point lies inside the sample's world limits."""
    params = random_plane(np.random.default_rng(3))
    model = model_of(params)
    lower, upper = sim_limits_mm(params, strokes_mm=STROKES_MM)
    inside = model.forward(np.random.default_rng(4).uniform(0, 1, (500, 3)) * STROKES_MM)
    assert np.all(inside >= lower) and np.all(inside <= upper)
