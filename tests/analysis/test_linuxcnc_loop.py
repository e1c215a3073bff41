"""The whole campaign loop with LinuxCNC in it, through the command line as a user runs it.

A hidden truth machine (`cpm simulate truth --seed`) stands for the real machine:

1. the nominal kinematics (p = d + d̄0, a reduced parameter file of zeros) as a LinuxCNC
   component (`cpm codegen --target linuxcnc`, halcompile), LinuxCNC headless;
2. `cpm plan ballbar` → `cpm campaign program` → the program runs in LinuxCNC with
   `campaign_log.hal` / `campaign_log.py` logging the joints it reached;
3. the ball bar's readings simulated from the truth at the logged joints (the ball
   located with the nominal controller at the pivot, the instrument's ±accuracy as
   uniform noise), written as a `Pose,Length` export → `cpm campaign import` →
   `cpm campaign merge` → `cpm calibrate ballbar`;
4. `cpm codegen --target linuxcnc` of the fit, halcompile, LinuxCNC with it;
5. the 150 mm XY circle about the pivot as a G2/G3 program, run and logged in both
   controllers; its error is the truth's radial deviation at the logged joints from
   the pivot (the truth at the joints LinuxCNC reached at the programmed centre).

Ground truth: the truth machine, and `cpm circle-test` (cpm's own simulation of the
same circle through the same controllers, 360 points a revolution) as the model's
prediction. The compensated circle's error must fall from the nominal controller's
value to within 2x the prediction. Marked `linuxcnc` and `slow` (about 2 min);
skipped, with the missing piece named, where LinuxCNC is not installed.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calibration.campaigns.instrument_setup import BallbarInstrument, setup_truth
from calibration.campaigns.log_merge import LOG_HEADER
from calibration.campaigns.measurements import read_ballbar_csv
from calibration.campaigns.program import read_poses
from calibration.campaigns.simulation import ballbar_lengths_mm, positions_mm
from cpm_model.machines.param_files import load_params, model_of
from tests.analysis.test_linuxcnc import (
    LINUXCNC_PYTHON,
    USER,
    _chown_tree,
    _require_linuxcnc,
    _run,
    _stop,
    _workdir,
    copy_script,
    one_linuxcnc_module_at_a_time,  # noqa: F401  (autouse: one LinuxCNC module at a time)
    start_linuxcnc,
)
from tests.helpers import BUILTIN

pytestmark = [pytest.mark.linuxcnc, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
TRUTH_SEED = 11
NOISE_SEED = 5
DWELL_S = 0.3
FEED_MM_MIN = 20000.0
CIRCLE_FEED_MM_MIN = 12000.0
RADIUS_MM = 150.0
PROGRAMS_TIMEOUT_S = 400.0
SETTLE_S = 0.1
"""Dwell before the circle program sets an index [s]."""
PIVOT_INDEX, ARC_INDEX = 1, 2
"""Pose indices of the circle program: at the programmed centre, along the arcs."""


def _cpm(*args, cwd: Path) -> str:
    """Run `cpm ARGS` as a user would (a subprocess); its standard output."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    result = subprocess.run(
        [sys.executable, "-m", "cpm_cli", *map(str, args)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    if result.returncode != 0:
        raise AssertionError(
            f"cpm {' '.join(map(str, args))}: exit {result.returncode}\n"
            f"{result.stdout}{result.stderr}"
        )
    return result.stdout


def _circle_program(center_mm) -> str:
    """The circle test as G-code (controller world frame): the centre (index 1, the
    pivot is set there), then CCW and CW full circles of RADIUS_MM in XY (index 2).
    The index is set SETTLE_S after each move: M68 can come a servo period before
    the joints' last step (see the campaign log checks)."""
    cx, cy, cz = (f"{v:.7f}" for v in center_mm)
    sx = f"{center_mm[0] + RADIUS_MM:.7f}"
    return (
        "\n".join(
            [
                "(cpm loop test: 150 mm circle, XY, about the ball-bar pivot)",
                "G21 G90 G94 G17 G40 G49 G80",
                "G61",
                "M68 E0 Q0",
                f"G1 X{cx} Y{cy} Z{cz} F{FEED_MM_MIN:g}",
                f"G4 P{SETTLE_S:g}",
                f"M68 E0 Q{PIVOT_INDEX}",
                "G4 P0.2",
                "M68 E0 Q0",
                f"G1 X{sx} Y{cy} Z{cz}",
                f"G4 P{SETTLE_S:g}",
                f"M68 E0 Q{ARC_INDEX}",
                f"G3 X{sx} Y{cy} I{-RADIUS_MM:.7f} J0 F{CIRCLE_FEED_MM_MIN:g}",
                f"G2 X{sx} Y{cy} I{-RADIUS_MM:.7f} J0",
                "M68 E0 Q0",
                "M2",
            ]
        )
        + "\n"
    )


def _read_log(path: Path) -> dict[str, np.ndarray]:
    """The campaign logger's CSV as columns (test-side reader, numpy only)."""
    lines = [line for line in path.read_text(encoding="utf-8").splitlines() if line]
    body = [line for line in lines if not line.startswith("#")]
    header = body[0].split(",")
    assert header == [*LOG_HEADER, "settled"], header
    data = np.array([[float(v) for v in row.split(",")] for row in body[1:]])
    return {name: data[:, j] for j, name in enumerate(header)} | {"joints": data[:, 2:5]}


class _Installed:
    """halcompile --install of a folder's cpmkins.comp; restores what was there before."""

    def __init__(self):
        self.target: Path | None = None
        self.backup: Path | None = None

    def install(self, folder: Path) -> None:
        out = _run(["halcompile", "--install", "cpmkins.comp"], folder)
        match = re.search(r"cp cpmkins\.so (\S+)", out)
        assert match, f"halcompile --install: no install folder in its output:\n{out}"
        target = Path(match.group(1)) / "cpmkins.so"
        if self.target is None:
            self.target = target
        assert target.is_file()

    def save(self, modules: Path, keep: Path) -> None:
        """Keep a copy of an installed cpmkins.so (a user's) before the first install."""
        existing = modules / "cpmkins.so"
        if existing.is_file():
            self.backup = keep / "cpmkins.so.saved"
            shutil.copy2(existing, self.backup)

    def restore(self) -> None:
        if self.target is None:
            return
        if self.backup is not None:
            shutil.copy2(self.backup, self.target)
        else:
            self.target.unlink(missing_ok=True)


def _linuxcnc(work: Path, kins: Path, runs: list[dict]) -> dict:
    """Start LinuxCNC on kins/cpmkins_sim.ini as the LinuxCNC user, run `runs` with the
    campaign logger (tests/analysis/linuxcnc_programs.py), stop it; the driver's result."""
    spec = {
        "hal": str(kins / "campaign_log.hal"),
        "logger": str(kins / "campaign_log.py"),
        "runs": runs,
    }
    name = kins.name
    (work / f"{name}_spec.json").write_text(json.dumps(spec), encoding="utf-8")
    copy_script("linuxcnc_programs.py", work)
    _chown_tree(work)
    proc = None
    with open(work / f"{name}_linuxcnc.log", "w", encoding="utf-8") as log:
        try:
            proc = start_linuxcnc(kins, kins / "cpmkins_sim.ini", log)
            drive = subprocess.run(
                [
                    "su",
                    USER,
                    "-c",
                    f"cd {work} && {LINUXCNC_PYTHON} linuxcnc_programs.py "
                    f"{name}_spec.json {name}_result.json",
                ],
                capture_output=True,
                text=True,
                timeout=PROGRAMS_TIMEOUT_S,
            )
            assert drive.returncode == 0, f"driver failed:\n{drive.stdout}{drive.stderr}"
        finally:
            if proc is not None:
                _stop(proc, str(work))
    result = json.loads((work / f"{name}_result.json").read_text(encoding="utf-8"))
    for run in result["runs"]:
        assert run["messages"] == [], run
        assert run["logger_status"] == 0, run["logger_output"]
    return result


def _path_error_um(controller, log: dict, center_mm) -> float:
    """max |radius - RADIUS_MM| [µm] of the path LinuxCNC ran, in its own world frame
    (cpm's forward of the controller's parameter set at the logged joints)."""
    on_arc = log["pose_index"] == ARC_INDEX
    world = model_of(controller).forward(log["joints"][on_arc])
    error = np.abs(np.linalg.norm(world - center_mm, axis=1) - RADIUS_MM) * 1e3
    return float(error.max())


def _circle_error_um(truth, log: dict) -> tuple[float, int]:
    """(max |radial error| [µm], samples) of a logged circle run on the truth machine:
    the radius from the truth's point at the joints reached at the programmed centre."""
    at_pivot = log["pose_index"] == PIVOT_INDEX
    on_arc = log["pose_index"] == ARC_INDEX
    assert at_pivot.sum() >= 100 and on_arc.sum() >= 1000
    pivot = positions_mm(truth, log["joints"][at_pivot].mean(axis=0))
    radial = np.linalg.norm(positions_mm(truth, log["joints"][on_arc]) - pivot, axis=1)
    return float(np.abs(radial - RADIUS_MM).max() * 1e3), int(on_arc.sum())


def test_campaign_in_linuxcnc_calibrates_the_circle():
    _require_linuxcnc()
    machine = BUILTIN
    work = _workdir()
    installed = _Installed()
    try:
        _cpm("simulate", "truth", "--seed", TRUTH_SEED, "--out", "truth.json", cwd=work)
        truth = load_params(work / "truth.json", machine=machine)
        _cpm("plan", "ballbar", "--out", "poses.csv", "--candidates", 200, "--starts", 1, cwd=work)
        nominal = {"model": "reduced", "gamma_deg": [0, 0, 0], "theta_deg": [0, 0, 0]}
        nominal["d0_mm"] = list(machine.d0_mm)
        (work / "nominal.json").write_text(json.dumps(nominal), encoding="utf-8")
        _cpm(
            "codegen",
            "--target",
            "linuxcnc",
            "--params",
            "nominal.json",
            "--out",
            "nominal",
            cwd=work,
        )
        _cpm(
            "campaign",
            "program",
            "--poses",
            "poses.csv",
            "--out",
            "campaign.ngc",
            "--dwell-s",
            DWELL_S,
            "--feed-mm-min",
            FEED_MM_MIN,
            cwd=work,
        )
        pivot_mm = np.array(machine.ballbar.pivot_mm)
        (work / "circle.ngc").write_text(_circle_program(pivot_mm), encoding="utf-8")

        # LinuxCNC's module folder (where halcompile --install copies to), beside its include
        modules = Path(shutil.which("halcompile")).resolve().parent.parent / "lib" / "linuxcnc"
        installed.save(modules / "modules", work)
        installed.install(work / "nominal")
        _linuxcnc(
            work,
            work / "nominal",
            [
                {"program": str(work / "campaign.ngc"), "log": str(work / "log.csv")},
                {"program": str(work / "circle.ngc"), "log": str(work / "circle_nominal.csv")},
            ],
        )

        # what the controller did at each pose: every sample in position, the pose's joints
        log = _read_log(work / "log.csv")
        n_poses = 32
        assert sorted(set(log["pose_index"].astype(int))) == list(range(1, n_poses + 1))
        assert np.all(log["settled"] == 1)  # M68 (immediate) waits for the move to end
        means = np.array(
            [log["joints"][log["pose_index"] == k].mean(axis=0) for k in range(1, n_poses + 1)]
        )
        off_um = []  # per pose: each sample's distance from the pose's last sample
        for k in range(1, n_poses + 1):
            joints = log["joints"][log["pose_index"] == k]
            off_um.append(np.abs(joints - joints[-1]).max(axis=1) * 1e3)
        first_um = max(float(off[0]) for off in off_um)
        later_um = max(float(off[1:].max()) for off in off_um)
        moving = sum(int(np.count_nonzero(off > 0.002)) for off in off_um)
        planned = read_poses(work / "poses.csv", machine).d_mm
        reached_um = float(np.abs(means - planned).max()) * 1e3
        print(
            f"log: {log['t_s'].size} samples; a pose's first sample at most {first_um:.3g} um "
            f"from its last, the others {later_um:.3g} um; {moving} samples > 2 nm off; "
            f"max |mean logged joints - planned readings| {reached_um:.3g} um"
        )
        # every sample with the index set is settled to the merge's default --settle-um 1
        assert max(first_um, later_um) <= 1.0
        assert reached_um <= 0.01

        # the ball bar read at the logged joints of the hidden truth, as an export
        located = setup_truth(truth, None, pivot_mm)
        rng = np.random.default_rng(NOISE_SEED)
        accuracy_mm = BallbarInstrument.of(machine).accuracy_um * 1e-3
        lengths = ballbar_lengths_mm(located, means, pivot_mm)
        lengths = lengths + rng.uniform(-accuracy_mm, accuracy_mm, lengths.shape)
        rows = ["Pose,Length", *(f"{k},{v:.4f}" for k, v in enumerate(lengths, start=1))]
        (work / "bar_export.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
        _cpm(
            "campaign",
            "import",
            "bar_export.csv",
            "--layout",
            "ballbar-readings",
            "--out",
            "readings.csv",
            cwd=work,
        )
        _cpm(
            "campaign",
            "merge",
            "--joints",
            "log.csv",
            "--readings",
            "readings.csv",
            "--out",
            "meas.csv",
            cwd=work,
        )
        meas = read_ballbar_csv(work / "meas.csv", machine)
        np.testing.assert_allclose(meas.d_mm, means, rtol=0, atol=1e-5)  # 10 nm: the tail
        np.testing.assert_allclose(meas.length_mm, lengths, rtol=0, atol=0.6e-4)  # 4 decimals
        _cpm("calibrate", "ballbar", "meas.csv", "--out", "fit.json", cwd=work)

        _cpm(
            "codegen",
            "--target",
            "linuxcnc",
            "--params",
            "fit.json",
            "--out",
            "calibrated",
            cwd=work,
        )
        installed.install(work / "calibrated")
        _linuxcnc(
            work,
            work / "calibrated",
            [{"program": str(work / "circle.ngc"), "log": str(work / "circle_calibrated.csv")}],
        )

        logs = {key: _read_log(work / f"circle_{key}.csv") for key in ("nominal", "calibrated")}
        nominal_um, n_nom = _circle_error_um(truth, logs["nominal"])
        calibrated_um, n_cal = _circle_error_um(truth, logs["calibrated"])
        path_um = {
            key: _path_error_um(load_params(work / f"{file}.json", machine), logs[key], pivot_mm)
            for key, file in (("nominal", "nominal"), ("calibrated", "fit"))
        }
        _cpm("circle-test", "--truth", "truth.json", "--out", "pred_nominal", cwd=work)
        _cpm(
            "circle-test",
            "--truth",
            "truth.json",
            "--controller",
            "fit.json",
            "--out",
            "pred_calibrated",
            cwd=work,
        )
        pred = {
            key: json.loads((work / f"pred_{key}" / "metrics.json").read_text())[
                "max_abs_radial_error_um"
            ]
            for key in ("nominal", "calibrated")
        }
        print(
            f"circle max |radial error|: nominal LinuxCNC {nominal_um:.2f} um ({n_nom} samples), "
            f"cpm circle-test {pred['nominal']:.2f} um; calibrated LinuxCNC {calibrated_um:.3f} "
            f"um ({n_cal} samples), cpm circle-test {pred['calibrated']:.3f} um"
        )
        print(
            "LinuxCNC's path off the programmed circle (its own world frame): "
            + ", ".join(f"{key} {v * 1e3:.0f} nm" for key, v in path_um.items())
        )
        assert max(path_um.values()) <= 0.1  # measured 45 nm inside, all along the arcs
        # the nominal controller in LinuxCNC is the nominal controller cpm simulates
        assert abs(nominal_um - pred["nominal"]) <= 0.01 * pred["nominal"]
        # compensation: the error falls from the nominal value to within 2x the prediction
        assert calibrated_um <= 2.0 * pred["calibrated"]
        assert calibrated_um < 0.1 * nominal_um
    finally:
        installed.restore()
        shutil.rmtree(work, ignore_errors=True)
