"""Drive a running LinuxCNC through its `linuxcnc` Python module (run by LinuxCNC's python3).

Usage: python3 linuxcnc_driver.py SPEC.json RESULT.json

SPEC: {"world_points": [[x, y, z], ...]          G1 moves (world frame, mm),
       "arc_points": [[x, y, z], ...], "arc_center": [x, y], "arc_cw": bool,
                                                 a G1 to the first, then G2/G3 arcs
                                                 (XY plane) through the others,
       "joint_targets": [[d1, d2, d3], ...],     joint-mode moves (mm),
       "limit_points": [[x, y, z], ...],         moves near the stroke ends, each
                                                 recorded with LinuxCNC's messages,
       "feed_mm_min": F}
RESULT: one record per point with the commanded and actual world positions and
joint positions as LinuxCNC's status channel reports them (full doubles), and the
operator messages (errors) of each limit move.
Standard library, the `linuxcnc` module and linuxcnc_session.py (copied beside this
file) only: this file does not import cpm.
"""

import json
import sys
import time

import linuxcnc
from linuxcnc_session import Session

TIMEOUT_S = 20.0


def main(spec_path, result_path):
    with open(spec_path, encoding="utf-8") as fh:
        spec = json.load(fh)
    session = Session(TIMEOUT_S)
    cmd, poll, wait_until = session.cmd, session.poll, session.wait_until
    messages = []

    def drain_errors():
        messages.extend(session.messages())

    def settle():
        """Wait for the interpreter to finish and motion to be in position."""
        cmd.wait_complete(TIMEOUT_S)
        wait_until(
            lambda s: s.interp_state == linuxcnc.INTERP_IDLE and s.inpos and s.queue == 0,
            "the move to end",
        )
        # The joint interpolator can still be closing in on the last point: wait until
        # the joint commands stop changing.
        last = None
        end = time.monotonic() + TIMEOUT_S
        while time.monotonic() < end:
            now = tuple(poll().joint_position[:3])
            if now == last:
                return
            last = now
            time.sleep(0.02)
        raise RuntimeError("timeout waiting for the joints to settle")

    def record(tag):
        s = poll()
        return {
            "tag": tag,
            "position": list(s.position[:3]),
            "actual_position": list(s.actual_position[:3]),
            "joint_position": list(s.joint_position[:3]),
            "joint_actual_position": list(s.joint_actual_position[:3]),
        }

    def mdi(line):
        session.set_mode(linuxcnc.MODE_MDI)
        cmd.mdi(line)
        settle()

    def g(value):
        return repr(float(value))

    session.start()
    out = {"kinematics_type": poll().kinematics_type, "points": [], "limits": []}
    out["home"] = record("home")
    feed = g(spec["feed_mm_min"])
    mdi("G21 G17 G90 G64 P0")
    for x, y, z in spec["world_points"]:
        mdi(f"G1 X{g(x)} Y{g(y)} Z{g(z)} F{feed}")
        out["points"].append(dict(record("grid"), target=[x, y, z]))
    arc = spec["arc_points"]
    cx, cy = spec["arc_center"]
    mdi(f"G1 X{g(arc[0][0])} Y{g(arc[0][1])} Z{g(arc[0][2])} F{feed}")
    out["points"].append(dict(record("circle"), target=arc[0]))
    word = "G2" if spec["arc_cw"] else "G3"
    prev = arc[0]
    for x, y, z in arc[1:]:
        i, j = cx - prev[0], cy - prev[1]
        mdi(f"{word} X{g(x)} Y{g(y)} I{g(i)} J{g(j)} F{feed}")
        out["points"].append(dict(record("circle"), target=[x, y, z]))
        prev = (x, y, z)
    drain_errors()
    out["messages_before_limits"] = list(messages)
    for x, y, z in spec["limit_points"]:
        messages.clear()
        before = record("before")
        session.set_mode(linuxcnc.MODE_MDI)
        cmd.mdi(f"G1 X{g(x)} Y{g(y)} Z{g(z)} F{feed}")
        cmd.wait_complete(TIMEOUT_S)
        time.sleep(0.3)
        settle()
        drain_errors()
        after = record("after")
        out["limits"].append(
            {"target": [x, y, z], "before": before, "after": after, "messages": list(messages)}
        )
    # Joint mode: each joint moved on its own, the world position from kinematicsForward.
    session.set_mode(linuxcnc.MODE_MANUAL)
    cmd.teleop_enable(0)
    cmd.wait_complete(TIMEOUT_S)
    wait_until(lambda s: s.motion_mode == linuxcnc.TRAJ_MODE_FREE, "joint mode")
    for target in spec["joint_targets"]:
        for jnt, value in enumerate(target):
            delta = value - poll().joint_position[jnt]
            cmd.jog(linuxcnc.JOG_INCREMENT, True, jnt, 100.0, delta)
            wait_until(
                lambda s, jnt=jnt, value=value: (
                    abs(s.joint_position[jnt] - value) < 1e-3 and s.inpos
                ),
                f"joint {jnt} to reach {value}",
            )
        out["points"].append(dict(record("joint"), target=target))
    drain_errors()
    out["messages"] = list(messages)
    with open(result_path, "w", encoding="utf-8") as fh:
        json.dump(out, fh)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
