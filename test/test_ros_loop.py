"""The closed loop through real topics: the three nodes as separate processes on a private domain.

mock_camera_robot renders the target, feature_tracker measures it, visual_servo_controller commands
the twist that the mock executes (the `loop` fixture of test/conftest.py). The error decays with
τ = 1 s (convergence_time_constant) at 30 Hz, so each run takes about 10 s. The recorded true
camera poses give the metrics that are asserted.
"""
import numpy as np
import pytest


@pytest.mark.parametrize('case, method', [
    ('case1_general', 'soco'), ('case1_general', 'ibvs'), ('case1_general', 'pbvs'),
    ('case3_rot180', 'soco'), ('case3_rot180', 'pbvs'),
    # experiment 3 for SOCO and IBVS; PBVS's wider image paths there pass 16 px from the border, where
    # the tracker drops border-clipped dots, so PBVS runs experiment 2
    ('exp3_rot60', 'soco'), ('exp3_rot60', 'ibvs'), ('exp2_pitch', 'pbvs'),
    # a miscalibrated CameraInfo: the goal is taught by showing, as in the paper
    ('case8_noisy_translation', 'soco')])
def test_loop_converges_through_ros(loop, case, method):
    run = loop(case, method)
    status, reason = run.servo()
    assert status == 'converged', reason
    m = run.metrics()
    conv = run.scenario.convergence
    # the controller decides on measured data; the true final errors are close to its thresholds (the
    # pose only with a true calibration: a wrong one biases the estimated pose, not the image error)
    assert m['final_feature_error_px'] < 2 * conv.feature_px
    if run.scenario.controller_camera == run.scenario.camera:
        assert m['final_position_error_m'] < 2 * conv.position_m
        assert m['final_rotation_error_deg'] < 2 * conv.rotation_deg
    assert m['min_image_margin_px'] > 0
    if method == 'soco' and case == 'case1_general':
        # the paper's central claim: SOCO's camera path is (nearly) PBVS's straight line
        assert m['camera_path_m'] < 1.05 * m['camera_straight_m']
    if method == 'soco' and case == 'case3_rot180':
        # ... and the 180 deg rotation about the optical axis without retreat
        assert m['max_retreat_m'] < 0.05


def test_ibvs_retreats_on_the_180_degree_rotation(loop):
    """Chaumette's conundrum, as in the paper (Fig. 9): IBVS backs away until the dots are lost."""
    run = loop('case3_rot180', 'ibvs')
    status, reason = run.servo(timeout=20.0)
    outcome = f'{status}: {reason}; retreat {run.metrics()["max_retreat_m"]:.2f} m'
    print(f'IBVS on case 3 through ROS: {outcome}')
    assert status != 'converged', outcome
    assert run.metrics()['max_retreat_m'] > 1.0, outcome   # once (of about 40 runs) 0.0: the reason says why


def test_live_parameters_change_the_convergence_rate_and_bad_ones_are_rejected(loop):
    # λ per tick (no time constant): 0.995 at 30 Hz, then 0.95 (ten times the decay per tick)
    run = loop('case1_general', 'soco', {'convergence_time_constant': 0.0, 'lambda': 0.995})
    run.wait_for_data()
    rec = run.recorder
    assert rec.enable(True)

    def decay_rate(seconds):
        """-d ln(feature error)/dt over the next `seconds`, from the controller's status."""
        rec.spin(0.3)
        start = len(rec.statuses)
        rec.spin(seconds)
        samples = [(float(v['features_stamp']), float(v['feature_error_max_px']))
                   for _, state, v in rec.statuses[start:] if state == 'servoing']
        t, e = np.array(samples).T
        return -np.polyfit(t, np.log(e), 1)[0]

    slow = decay_rate(1.5)
    result, = rec.set_parameters('visual_servo_controller', {'lambda': 1.0})
    assert not result.successful and 'lambda: must lie in (0, 1)' in result.reason
    result, = rec.set_parameters('visual_servo_controller', {'twist_topic': 'elsewhere'})
    assert not result.successful and 'read-only' in result.reason
    still_slow = decay_rate(1.0)
    result, = rec.set_parameters('visual_servo_controller', {'lambda': 0.95})
    assert result.successful, result.reason
    fast = decay_rate(1.0)
    # (3.17) bounds the decrease from below only, so the rate at one λ varies along the path (measured at
    # 0.995: 0.06 then 0.13 /s in one run); the rejected sets left it far below the accepted λ's
    print(f'\ndecay rates: {slow:.3f}, {still_slow:.3f}, {fast:.3f} /s')
    assert fast > 4 * max(slow, still_slow), (slow, still_slow, fast)


def test_disabling_stops_motion_and_a_dead_camera_commands_zero_within_the_feature_timeout(loop):
    run = loop('case1_general', 'soco')
    run.wait_for_data()
    rec, processes = run.recorder, run.processes
    assert rec.enable(True)
    assert rec.spin_until(lambda: rec.state() == 'servoing', 10.0), rec.statuses[-1]
    rec.spin(0.5)
    assert rec.enable(False)
    rec.spin(0.5)
    assert rec.state() == 'disabled', rec.statuses[-1]
    still = [T for t, T in sorted(rec.poses, key=lambda p: p[0])[-5:]]
    assert all(np.array_equal(T, still[0]) for T in still), 'the arm still moves after ~/enable false'
    assert rec.enable(True)
    assert rec.spin_until(lambda: rec.state() == 'servoing', 10.0), rec.statuses[-1]
    rec.spin(0.5)
    processes.stop('mock_camera_robot')            # the camera (and the arm) die
    last_image = max(t for t, _ in rec.features)
    rec.spin(1.0)
    assert rec.state() == 'lost', rec.statuses[-1]
    late = [(t - last_image, w) for t, w in rec.twists if t > last_image + 0.3 + 0.05]
    assert late, 'no twist after the feature timeout'
    assert all(not np.any(w) for _, w in late), [x for x in late if np.any(x[1])][:3]  # feature_timeout 0.3 s


def test_five_dof_mask_holds_omega_y_at_exactly_zero_with_the_crs_a255_config(loop):
    """config/crs_a255.yaml (sped up) with camera-twist output, the mock arm without the wy axis, a
    pure-translation experiment. The file's hand_eye would publish the twist in the tool frame: identity
    here (the free-flying mock takes camera-frame twists)."""
    scenario_target = {'target_file': ''}   # the dots the mock renders, not those of crs_a255_dots.yaml
    camera_twist = {'space': 'camera', 'hand_eye': [0.0] * 6}
    run = loop('exp1_translation', 'soco', {'linear_velocity_limit': 0.1, **scenario_target, **camera_twist},
               params_file='crs_a255.yaml', mock={'ignored_axis': 'wy'}, tracker=scenario_target)
    status, reason = run.servo()
    assert status == 'converged', reason
    twists = np.array([w for _, w in run.recorder.twists])
    assert len(twists) > 50 and np.all(twists[:, 4] == 0.0)
    assert np.abs(twists[:, 3]).max() > 0 and np.abs(twists[:, 5]).max() > 0
    assert np.abs(twists[:, :3]).max() <= 0.1 and np.abs(twists[:, 3:]).max() <= 0.2
