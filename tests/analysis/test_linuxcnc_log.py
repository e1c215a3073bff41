"""The campaign logger `campaign_log.py` without LinuxCNC: a stand-in `halsampler` on PATH
prints known tagged samples (as LinuxCNC's halsampler -t does: the sample number, then
the values of the sampler's pins), and the log the script writes must be those samples,
read back by `cpm campaign merge`'s reader, with the lost samples (gaps in the numbers)
counted. LinuxCNC itself runs the logger in tests/analysis/test_linuxcnc_loop.py.
"""

from __future__ import annotations

import ast
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from analysis.deployment.linuxcnc import component_files
from analysis.deployment.linuxcnc_log import log_files, log_script_text
from calibration.campaigns.log_merge import SettleSpec, read_joint_log, settled_joints
from cpm_cli.main import main
from cpm_model.core.exceptions import InputError
from cpm_model.machines.machine_file import example_machine_path, load_example_machine, load_machine
from tests.helpers import BUILTIN

# t_s, pose index, j0, j1, j2 [mm], settled: pose 1 settling, pose 2 in position
SAMPLES = [
    (0.001, 1, 10.000004, 20.0, 30.0, 0),
    (0.002, 1, 10.0, 20.0, 30.0, 1),
    (0.003, 1, 10.0, 20.0, 30.0, 1),
    (0.004, 2, 110.5, 120.25, 130.125, 1),
    (0.008, 2, 110.5, 120.25, 130.125, 1),
    (0.009, 2, 110.5, 120.25, 130.125, 1),
]
TAGS = [7, 8, 9, 10, 14, 15]  # halsampler numbers: 3 samples lost after tag 10


def _fake_halsampler(folder, wait: bool) -> dict:
    """A `halsampler` on PATH printing SAMPLES (an 'overrun' line at the gap); it then
    exits, or with `wait` sleeps until it is terminated."""
    lines = []
    for tag, sample in zip(TAGS, SAMPLES, strict=True):
        if tag == 14:
            lines.append("overrun")
        t, k, j0, j1, j2, s = sample
        lines.append(f"{tag} {t:.6f} {k:.6f} {j0:.6f} {j1:.6f} {j2:.6f} {s}")
    script = folder / "halsampler"
    script.write_text(
        f"#!{sys.executable}\nimport sys, time\n"
        f"assert sys.argv[1:] == ['-c', '0', '-t'], sys.argv\n"
        f"print({chr(10).join(lines)!r}, flush=True)\n"
        f"open({str(folder / 'printed')!r}, 'w').close()\n" + ("time.sleep(60)\n" if wait else ""),
        encoding="utf-8",
    )
    script.chmod(0o755)
    return dict(os.environ, PATH=f"{folder}{os.pathsep}{os.environ['PATH']}")


@pytest.fixture
def logger(tmp_path):
    for name, text in log_files(BUILTIN.record()).items():
        (tmp_path / name).write_text(text, encoding="utf-8")
    return tmp_path / "campaign_log.py"


def _check_log(path) -> None:
    log = read_joint_log(path, BUILTIN)  # the merge's reader, machine record checked
    want = np.array(SAMPLES, dtype=float)
    np.testing.assert_array_equal(log.t_s, want[:, 0])
    np.testing.assert_array_equal(log.pose_index, want[:, 1].astype(int))
    np.testing.assert_allclose(log.joints_mm, want[:, 2:5], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(log.settled, want[:, 5] == 1)
    reached = settled_joints(log, SettleSpec(settle_um=1.0, min_samples=2))
    assert reached[1][1] == 2  # the unsettled first sample of pose 1 is left out
    np.testing.assert_allclose(reached[2][0], [110.5, 120.25, 130.125], rtol=0, atol=1e-12)


def test_the_logger_writes_the_joint_log_the_merge_reads(tmp_path, logger):
    env = _fake_halsampler(tmp_path, wait=False)
    out = tmp_path / "log.csv"
    run = subprocess.run(
        [sys.executable, str(logger), str(out)], env=env, capture_output=True, text=True, timeout=30
    )
    assert run.returncode == 1, run.stderr  # samples were lost
    assert "6 samples, 3 lost" in run.stderr
    text = out.read_text(encoding="utf-8")
    assert "lost in the FIFO (gaps in its numbers): 3" in text
    assert not (tmp_path / "log.csv.part").exists()
    _check_log(out)
    # an existing log is never overwritten
    again = subprocess.run(
        [sys.executable, str(logger), str(out)], env=env, capture_output=True, text=True, timeout=30
    )
    assert again.returncode == 2 and "exists" in again.stderr
    assert out.read_text(encoding="utf-8") == text


def test_the_logger_stops_on_ctrl_c_and_writes_the_whole_log(tmp_path, logger):
    env = _fake_halsampler(tmp_path, wait=True)
    out = tmp_path / "log.csv"
    proc = subprocess.Popen(
        [sys.executable, str(logger), str(out)], env=env, stderr=subprocess.PIPE, text=True
    )
    assert proc.stderr.readline().startswith(f"campaign_log.py: logging into {out}")
    end = time.monotonic() + 20.0
    while not (tmp_path / "printed").exists() and time.monotonic() < end:
        time.sleep(0.02)  # the stand-in has printed its samples
    time.sleep(0.1)
    assert proc.poll() is None and not out.exists()  # nothing before it stops
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 1, err
    _check_log(out)


def test_a_log_carries_the_machine_record_and_another_machine_refuses_it(tmp_path, logger):
    env = _fake_halsampler(tmp_path, wait=False)
    out = tmp_path / "log.csv"
    subprocess.run([sys.executable, str(logger), str(out)], env=env, timeout=30, check=False)
    assert out.read_text(encoding="utf-8").splitlines()[0] == "# machine: " + json.dumps(
        BUILTIN.record()
    )
    with pytest.raises(InputError, match="line 1: machine: recorded for machine"):
        read_joint_log(out, load_example_machine("long_strokes"))


def _comments(tree: ast.Module) -> list[str]:
    """The script's COMMENTS constant (the log's leading lines), read without running it."""
    node = next(
        n.value for n in tree.body if isinstance(n, ast.Assign) and n.targets[0].id == "COMMENTS"
    )
    return ast.literal_eval(node)


def test_a_hostile_machine_name_stays_a_comment_of_the_script():
    plain = ast.parse(log_script_text({"name": "m", "fingerprint": "0"}))
    record = {"name": 'x"""\nimport os; os.remove("f") #\'\'\'\\', "fingerprint": "0"}
    hostile = ast.parse(log_script_text(record))
    assert [type(n) for n in hostile.body] == [type(n) for n in plain.body]
    assert _comments(hostile)[0] == "# machine: " + json.dumps(record)


def test_the_sampler_joins_the_servo_thread_only_after_its_pins_are_netted():
    """LinuxCNC's sampler starts with its enable pin TRUE (sampler.c): on the thread
    before `net ... => sampler.0.enable`, it would log samples at pose index 0 (seen in a
    LinuxCNC run as index-0 rows at the head of the first log). The gate runs before it."""
    from analysis.deployment.linuxcnc_log import log_hal_text

    lines = [line.split() for line in log_hal_text().splitlines() if line and line[0] != "#"]
    nets = [k for k, words in enumerate(lines) if words[0] == "net"]
    addf = {words[1]: k for k, words in enumerate(lines) if words[0] == "addf"}
    assert any("sampler.0.enable" in lines[k] for k in nets)
    assert addf["sampler.0"] > max(nets)
    assert addf["cpm-log-clock"] < addf["cpm-log-gate"] < addf["sampler.0"]


def test_codegen_writes_the_logger_beside_the_sim_configuration(tmp_path):
    """`cpm codegen --target linuxcnc --machine FILE` writes the logging files, and the
    log records that machine (the one --machine names, not the built-in one)."""
    machine_file = example_machine_path("long_strokes")
    other = load_machine(machine_file)
    params = tmp_path / "nominal.json"
    params.write_text(
        json.dumps(
            {
                "model": "reduced",
                "gamma_deg": [0, 0, 0],
                "theta_deg": [0, 0, 0],
                "d0_mm": list(other.d0_mm),
            }
        ),
        encoding="utf-8",
    )
    out = tmp_path / "kins"
    argv = ["codegen", "--target", "linuxcnc", "--params", str(params), "--out", str(out)]
    assert main([*argv, "--machine", str(machine_file)]) == 0
    assert [p.name for p in sorted(out.iterdir())] == sorted(component_files())
    hal = (out / "campaign_log.hal").read_text(encoding="utf-8")
    assert "net cpm-log-pose motion.analog-out-00 =>" in hal  # the campaign program's index
    script = (out / "campaign_log.py").read_text(encoding="utf-8")
    assert _comments(ast.parse(script))[0] == "# machine: " + json.dumps(other.record())
