"""A session with a running LinuxCNC through its `linuxcnc` Python module.

The status, command and error channels, waits on the status channel, and the operator's
start (E-stop reset, machine on, all joints homed). Imported by linuxcnc_driver.py and
linuxcnc_programs.py, which LinuxCNC's python3 runs with this file copied beside them
(the tests' `copy_script`). Standard library and the `linuxcnc` module only: this file
does not import cpm.
"""

import time
from dataclasses import dataclass, field

import linuxcnc

__all__ = ["Session"]

POLL_S = 0.01  # between two reads of the status channel while waiting


@dataclass(frozen=True)
class Session:
    """The channels of a running LinuxCNC; `timeout_s` [s] bounds each command and wait."""

    timeout_s: float
    stat: linuxcnc.stat = field(default_factory=linuxcnc.stat)
    cmd: linuxcnc.command = field(default_factory=linuxcnc.command)
    err: linuxcnc.error_channel = field(default_factory=linuxcnc.error_channel)

    def poll(self):
        """The status channel, refreshed."""
        self.stat.poll()
        return self.stat

    def wait_until(self, predicate, what, timeout_s=None):
        """Poll until `predicate(status)` holds; RuntimeError naming `what` after
        `timeout_s` [s] (the session's by default)."""
        end = time.monotonic() + (self.timeout_s if timeout_s is None else timeout_s)
        while time.monotonic() < end:
            if predicate(self.poll()):
                return
            time.sleep(POLL_S)
        raise RuntimeError(f"timeout waiting for {what}")

    def messages(self):
        """The operator messages (errors) queued since the last call, oldest first."""
        out = []
        while True:
            item = self.err.poll()
            if not item:
                return out
            out.append(item[1])

    def set_mode(self, mode):
        """Switch to `mode` (linuxcnc.MODE_MANUAL, MODE_MDI, MODE_AUTO) and wait for it."""
        self.cmd.mode(mode)
        self.cmd.wait_complete(self.timeout_s)

    def start(self):
        """What an operator does first: once the status channel answers, reset the E-stop,
        switch the machine on and home all joints (manual mode)."""
        self.wait_until(lambda s: s.kinematics_type != 0, "the status channel")
        self.cmd.state(linuxcnc.STATE_ESTOP_RESET)
        self.cmd.wait_complete(self.timeout_s)
        self.cmd.state(linuxcnc.STATE_ON)
        self.cmd.wait_complete(self.timeout_s)
        self.set_mode(linuxcnc.MODE_MANUAL)
        self.cmd.home(-1)
        self.wait_until(lambda s: all(s.homed[:3]) and s.inpos, "homing")
