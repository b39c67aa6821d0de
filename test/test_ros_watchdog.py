"""The loop behind command_watchdog when the controller dies, stalls or is stopped (issue #20).

The mock runs with `command_timeout: 10`: like ros2_control's JointGroupVelocityController it holds
the last command it received (for 10 s), so whatever stops the arm here is the watchdog (or the
controller's own zero on exit). Joint space on the A255 (a255_exp3_rot60), camera space on the
free-flying mock (exp3_rot60), at config/mock_demo.yaml's τ = 2 s.
"""
import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import TwistStamped
from std_msgs.msg import Float64MultiArray

from socovs_ros.core.drive import SETTLED
from socovs_ros.core.pose import invert_transform, theta_u
from socovs_ros.nodes.conversions import RECORD_QOS, twist_from_msg
from socovs_ros.tools.ros_processes import CONTROLLER
from test_ros_arm import in_model_order

HOLDING_MOCK = {'command_timeout': 10.0}
#: the watchdog's defaults in config/mock_demo.yaml: rate_hz 30, command_timeout two periods
PERIOD_S = 1.0 / 30.0
COMMAND_TIMEOUT_S = 2 * PERIOD_S
#: what a loaded 2-core machine may add to "within command_timeout plus one period": the zero's way to
#: the mock and the scheduling of three processes
DELIVERY_S = 0.1
#: the issue's bound on the arm's motion after kill -9 of the controller (rad; m and rad for the camera)
KILL_MOTION = 0.01
#: the watchdog needs command_timeout + a period to notice: the kill comes once the commanded speed is
#: below this (rad/s, m/s), as in the last seconds of servoing; at the start of exp3_rot60 (0.5 rad/s)
#: no watchdog of a 30 Hz loop can keep 0.01 rad (it would have to act within 20 ms, under a period)
KILL_SPEED = 0.05
#: the mock's drives (config/mock_demo.yaml: a first-order loop, core.drive) come to rest this long after
#: a zero reaches them: the exponential from 1 rad/s down to core.drive.SETTLED
TIME_CONSTANT_S = yaml.safe_load((Path(__file__).resolve().parents[1] / 'config' / 'mock_demo.yaml')
                                 .read_text())['mock_camera_robot']['ros__parameters']['time_constant_s']
SETTLE_S = TIME_CONSTANT_S * math.log(1.0 / SETTLED)


def servoing(run):
    rec = run.recorder
    run.wait_for_data()
    assert rec.enable(True)
    assert rec.spin_until(lambda: rec.state() == 'servoing', 15.0), rec.statuses[-1:]


def arm_commands(rec, space: str) -> list:
    """(receive time, values) of what the arm received (the watchdog's output)."""
    return rec.joint_commands if space == 'joint' else rec.twists


def controller_output(rec, space: str) -> list:
    """Subscribe to the controller's own command topic (before the watchdog); the list it fills."""
    received = []
    if space == 'joint':
        rec.node.create_subscription(Float64MultiArray, f'{CONTROLLER}/commands',
                                     lambda m: received.append((time.time(), np.array(m.data))), RECORD_QOS)
    else:
        rec.node.create_subscription(TwistStamped, f'{CONTROLLER}/twist',
                                     lambda m: received.append((time.time(), twist_from_msg(m))), RECORD_QOS)
    return received


def joints(run) -> tuple:
    """Stamps (N,) and positions (N, n) of the mock's joint states, in time order."""
    states = sorted(run.recorder.joint_states, key=lambda s: s[0])
    stamps, q, _ = in_model_order(states, run.scenario.robot.model.joint_names)
    return stamps, q


def camera_motion(poses, since: float) -> float:
    """The largest translation (m) or rotation (rad) of the true camera after `since` from its pose then."""
    poses = sorted(poses, key=lambda p: p[0])
    start = [T for t, T in poses if t <= since][-1]
    moves = [invert_transform(start) @ T for t, T in poses if t > since]
    return max(max(np.linalg.norm(D[:3, 3]), np.linalg.norm(theta_u(D[:3, :3]))) for D in moves)


def kill_when_slow(run, space: str) -> tuple:
    """Wait until the arm's commanded speed is below KILL_SPEED (still servoing), kill -9 the controller:
    (kill time, the last command the arm got before)."""
    rec = run.recorder
    commands = arm_commands(rec, space)

    def slow():
        return commands and 0 < np.abs(commands[-1][1]).max() < KILL_SPEED and rec.state() == 'servoing'
    assert rec.spin_until(slow, 30.0), (rec.statuses[-1:], commands[-1:])
    last = commands[-1][1]
    os.killpg(run.processes.processes[CONTROLLER].pid, signal.SIGKILL)
    return time.time(), last


def test_kill_9_of_the_controller_leaves_the_arm_within_0_01_rad_in_joint_space(loop):
    run = loop('a255_exp3_rot60', 'soco', mock=HOLDING_MOCK, fast=False)
    servoing(run)
    killed, last = kill_when_slow(run, 'joint')
    run.recorder.spin(2.0 + SETTLE_S)
    stamps, q = joints(run)
    at_kill = q[stamps <= killed][-1]
    after = q[stamps > killed]
    motion = np.abs(after - at_kill).max()
    held = 10.0 * np.abs(last).max()         # the mock alone would have held the last command for 10 s
    print(f'\nkill -9 at commanded |q̇| {np.abs(last).max():.3f} rad/s: the arm moved {motion:.4f} rad after '
          f'(without the watchdog: {held:.2f} rad)')
    assert len(after) > 30 and motion < KILL_MOTION < held
    assert np.array_equal(after[-1], after[len(after) // 2])    # and then still
    settled = killed + COMMAND_TIMEOUT_S + PERIOD_S + DELIVERY_S
    late = [v for t, v in run.recorder.joint_commands if t > settled]
    assert len(late) > 30 and not any(np.any(v) for v in late)    # zeros at a steady rate, nothing else


def test_kill_9_of_the_controller_stops_the_camera_within_0_01_in_camera_space(loop):
    run = loop('exp3_rot60', 'soco', mock=HOLDING_MOCK, fast=False)
    servoing(run)
    killed, last = kill_when_slow(run, 'camera')
    run.recorder.spin(2.0)
    motion = camera_motion(run.recorder.poses, killed)
    print(f'\nkill -9 at commanded |twist| {np.abs(last).max():.3f}: the camera moved {motion:.4f} m or rad '
          f'(without the watchdog: {10.0 * np.abs(last).max():.2f})')
    assert motion < KILL_MOTION < 10.0 * np.abs(last).max()
    settled = killed + COMMAND_TIMEOUT_S + PERIOD_S + DELIVERY_S
    late = [w for t, w in run.recorder.twists if t > settled]
    assert len(late) > 30 and not any(np.any(w) for w in late)


def test_a_stalled_controller_stops_the_arm_within_the_timeout_and_the_loop_recovers(loop):
    run = loop('a255_exp3_rot60', 'soco', mock=HOLDING_MOCK, fast=False)
    servoing(run)
    rec = run.recorder
    rec.spin(1.0)
    assert rec.spin_until(lambda: np.any(rec.joint_commands[-1][1]), 10.0), \
        (rec.statuses[-1], rec.watchdog_statuses[-1])       # the arm moves (once in ~4 runs not yet here)
    controller = run.processes.processes[CONTROLLER]
    os.kill(controller.pid, signal.SIGSTOP)             # a process that hangs: alive, silent
    stalled = time.time()
    try:
        rec.spin(1.5 + SETTLE_S)
    finally:
        os.kill(controller.pid, signal.SIGCONT)
    resumed = time.time()
    commands = [(t, v) for t, v in rec.joint_commands if t < resumed]
    moving = [t for t, v in commands if np.any(v)]
    assert moving, (len(commands), run.processes.log_tail('command_watchdog', 10), rec.statuses[-1],
                    rec.watchdog_statuses[-1])
    last_moving = moving[-1]
    first_zero = min(t for t, v in commands if t > last_moving)
    print(f'\nstalled: the first zero came {1e3 * (first_zero - last_moving):.0f} ms after the last moving '
          f'command (command_timeout {1e3 * COMMAND_TIMEOUT_S:.0f} ms + a period {1e3 * PERIOD_S:.0f} ms)')
    assert first_zero - last_moving <= COMMAND_TIMEOUT_S + PERIOD_S + DELIVERY_S, \
        (last_moving - stalled, first_zero - last_moving)
    assert not any(np.any(v) for t, v in commands if t > last_moving)      # no moving command after
    stamps, q = joints(run)
    still = q[(stamps > first_zero + DELIVERY_S + SETTLE_S) & (stamps < resumed)]   # the drives at rest
    assert len(still) > 20 and np.array_equal(still[0], still[-1]), (len(still), last_moving - stalled)
    # SIGCONT: the controller answers fresh images again and the watchdog forwards its commands
    assert rec.spin_until(lambda: rec.state() == 'converged', 60.0), (rec.statuses[-1], run.processes.dead())
    assert any(np.any(v) for t, v in rec.joint_commands if t > resumed)


@pytest.mark.parametrize('case, space, sig', [('a255_exp3_rot60', 'joint', signal.SIGINT),
                                              ('exp3_rot60', 'camera', signal.SIGTERM)])
def test_sigint_and_sigterm_of_the_controller_while_servoing_send_a_zero_and_exit_0(loop, case, space, sig):
    run = loop(case, 'soco', mock=HOLDING_MOCK, fast=False)
    output = controller_output(run.recorder, space)
    servoing(run)
    run.recorder.spin(1.0)
    assert output and np.any(output[-1][1])                # moving
    controller = run.processes.processes[CONTROLLER]
    os.killpg(controller.pid, sig)
    assert controller.wait(10) == 0
    run.recorder.spin(0.5)
    assert not np.any(output[-1][1]), output[-3:]            # its last command: exactly zero
    log = run.processes.log_tail(CONTROLLER, 50)
    assert 'Traceback' not in log, log
