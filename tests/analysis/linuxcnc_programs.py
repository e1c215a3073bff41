"""Run G-code programs in a running LinuxCNC, each logged by the campaign logger.

Usage: python3 linuxcnc_programs.py SPEC.json RESULT.json   (LinuxCNC's python3)

SPEC: {"hal": "campaign_log.hal",                  loaded once with halcmd -f
       "logger": "campaign_log.py",                the script that writes each log
       "runs": [{"program": "campaign.ngc", "log": "log.csv"}, ...]}
What an operator does: home, load the logging configuration, start the logger, run
the program (cycle start), wait for M2, stop the logger (Ctrl-C). RESULT: per run the
program's run time [s], the operator messages and the logger's exit status and output.
Standard library, the `linuxcnc` module and linuxcnc_session.py (copied beside this
file) only: this file does not import cpm.
"""

import json
import signal
import subprocess
import sys
import time

import linuxcnc
from linuxcnc_session import Session

TIMEOUT_S = 30.0
PROGRAM_TIMEOUT_S = 600.0
DRAIN_S = 1.0  # after M2: halsampler has read the FIFO (it polls every few ms)


def main(spec_path, result_path):
    with open(spec_path, encoding="utf-8") as fh:
        spec = json.load(fh)
    session = Session(TIMEOUT_S)
    cmd, wait_until, messages = session.cmd, session.wait_until, session.messages
    session.start()
    cmd.teleop_enable(1)
    cmd.wait_complete(TIMEOUT_S)
    subprocess.run(["halcmd", "-f", spec["hal"]], check=True, timeout=TIMEOUT_S)
    result = {"runs": [], "messages_before": messages()}
    for run in spec["runs"]:
        logger = subprocess.Popen(
            [sys.executable, spec["logger"], run["log"]],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        ready = logger.stdout.readline()  # the logger's first line: it is ready
        if not ready.startswith("campaign_log.py: logging into"):
            raise RuntimeError(f"the logger did not start: {ready!r}")
        time.sleep(0.5)  # halsampler attached to the FIFO
        session.set_mode(linuxcnc.MODE_AUTO)
        cmd.program_open(run["program"])
        cmd.wait_complete(TIMEOUT_S)
        start = time.monotonic()
        cmd.auto(linuxcnc.AUTO_RUN, 0)
        wait_until(lambda s: s.interp_state != linuxcnc.INTERP_IDLE, "the program to start")
        wait_until(
            lambda s: s.interp_state == linuxcnc.INTERP_IDLE and s.queue == 0 and s.inpos,
            f"{run['program']} to end",
            PROGRAM_TIMEOUT_S,
        )
        seconds = time.monotonic() - start
        time.sleep(DRAIN_S)
        logger.send_signal(signal.SIGINT)
        output, _ = logger.communicate(timeout=TIMEOUT_S)
        result["runs"].append(
            {
                "program": run["program"],
                "seconds": seconds,
                "messages": messages(),
                "logger_status": logger.returncode,
                "logger_output": output,
            }
        )
    with open(result_path, "w", encoding="utf-8") as fh:
        json.dump(result, fh)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
