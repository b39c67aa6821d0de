"""core.command_gate without rclpy: what the command watchdog forwards and when it zeros the arm."""
import math

import pytest

from socovs_ros.core.command_gate import CommandGate, GateLimits, age_problem, command_problem

SPEED = (1.0, 1.0, 2.0, 2.0, 3.0)          # rad/s, like the A255's URDF
LIMITS = GateLimits(SPEED, command_timeout=0.066, heartbeat_timeout=0.5)


def gate_with_heartbeat(now=10.0):
    gate = CommandGate(LIMITS)
    gate.heartbeat(now)
    return gate


def test_a_fresh_command_inside_the_limits_is_forwarded_and_counts_as_forwarded():
    gate = gate_with_heartbeat()
    assert gate.check([1.0, -1.0, 2.0, -2.0, 3.0], 10.01) == ''       # at the limits exactly
    assert gate.last_forwarded == 10.01
    assert gate.idle(10.01 + 0.065) == ''


@pytest.mark.parametrize('values, words', [
    ([0.1] * 4, 'has 4 values, expected 5'),
    ([0.1] * 6, 'has 6 values, expected 5'),
    ([0.1, math.nan, 0.0, 0.0, 0.0], 'value 1 is nan'),
    ([0.1, 0.0, math.inf, 0.0, 0.0], 'value 2 is inf'),
    ([0.0, 0.0, 0.0, 0.0, -3.001], 'value 4 is -3.001, beyond its speed limit 3'),
])
def test_a_wrong_size_a_non_finite_value_or_a_speed_beyond_the_limit_is_zeroed_with_the_reason(values, words):
    gate = gate_with_heartbeat()
    assert words in gate.check(values, 10.01)
    assert gate.last_forwarded == -math.inf            # not forwarded: the arm gets zeros from the timer


def test_the_speed_check_allows_only_the_rounding_of_scaling_into_the_box():
    assert command_problem([3.0 * (1 + 1e-12)] * 1, GateLimits((3.0,), 1.0, 1.0)) == ''
    assert command_problem([3.0 * (1 + 1e-6)] * 1, GateLimits((3.0,), 1.0, 1.0)) != ''


def test_without_a_fresh_heartbeat_even_a_good_command_is_zeroed():
    gate = CommandGate(LIMITS)
    assert gate.check([0.0] * 5, 1.0) == 'no controller heartbeat yet'
    gate.heartbeat(1.0)
    assert gate.check([0.0] * 5, 1.5) == ''
    assert 'controller heartbeat 0.501 s old (limit 0.500 s)' in gate.check([0.0] * 5, 1.501)
    assert 'controller heartbeat 0.501 s old' in gate.idle(1.501)


def test_idle_zeros_before_the_first_command_and_once_the_last_is_older_than_the_timeout():
    gate = gate_with_heartbeat(0.0)
    assert gate.idle(0.01) == 'no command yet'
    assert gate.check([0.5] * 5, 0.1) == ''
    assert gate.idle(0.1 + 0.065) == ''
    assert gate.idle(0.1 + 0.067) == 'last command 0.067 s old (limit 0.066 s)'


def test_a_stamped_command_must_be_younger_than_the_timeout_and_not_from_the_future():
    gate = CommandGate(GateLimits((0.05,) * 3 + (0.5,) * 3, 0.066, 0.5))
    gate.heartbeat(0.0)
    twist = [0.01, 0.0, 0.0, 0.0, 0.0, 0.1]
    assert gate.check(twist, 0.1, stamp=99.99, stamp_now=100.0) == ''
    assert 'command stamp 0.070 s old' in gate.check(twist, 0.1, stamp=99.93, stamp_now=100.0)
    assert 'command stamp 0.020 s in the future' in gate.check(twist, 0.1, stamp=100.02, stamp_now=100.0)
    assert 'value 5 is 0.6, beyond' in gate.check([0.0] * 5 + [0.6], 0.1, stamp=100.0, stamp_now=100.0)


def test_an_age_is_fresh_only_inside_zero_to_the_timeout():
    assert age_problem('x', 0.0, 1.0) == '' and age_problem('x', 1.0, 1.0) == ''
    assert 'in the future' in age_problem('x', -1e-6, 1.0)        # a clock that ran backwards
    assert 'old' in age_problem('x', math.nan, 1.0) and 'old' in age_problem('x', math.inf, 1.0)


def test_a_clock_that_runs_backwards_makes_the_watchdog_zero():
    gate = gate_with_heartbeat(5.0)
    assert gate.check([0.0] * 5, 5.0) == ''
    assert 'in the future' in gate.idle(4.0)
