import math

import numpy as np
import pytest

from jaxnav.nav import PID, DiffDriveConfig, PIDConfig, WheelController, body_velocity, wheel_speeds
from jaxnav.nav.control import integrate_pose

DRIVE = DiffDriveConfig()


def test_wheel_speeds_invert_body_velocity_and_saturate_along_the_same_curvature():
    for v, w in [(0.1, 0.0), (0.0, 1.0), (0.15, -1.0), (-0.05, 0.3)]:
        np.testing.assert_allclose(body_velocity(*wheel_speeds(v, w, DRIVE), DRIVE), (v, w), atol=1e-12)
    left, right = wheel_speeds(1.0, 4.0, DRIVE)  # far beyond the wheels' limit
    assert max(abs(left), abs(right)) == pytest.approx(DRIVE.max_wheel_speed)
    v, w = body_velocity(left, right, DRIVE)
    assert w / v == pytest.approx(4.0)


def test_arc_integration_matches_fine_euler():
    pose = np.array([1.0, -0.5, 0.3])
    exact = integrate_pose(pose, 0.2, 1.1, 2.0)
    p = pose.copy()
    for _ in range(20000):
        p = p + 1e-4 * np.array([0.2 * math.cos(p[2]), 0.2 * math.sin(p[2]), 1.1])
    np.testing.assert_allclose(exact[:2], p[:2], atol=1e-4)
    assert math.remainder(exact[2] - p[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(
        integrate_pose(pose, 0.2, 0.0, 1.0)[:2], pose[:2] + 0.2 * np.array([math.cos(0.3), math.sin(0.3)])
    )


def test_pid_anti_windup_and_limits():
    pid = PID(PIDConfig(kp=1.0, ki=5.0, output_limit=1.0))
    for _ in range(500):  # a large error held for 5 s saturates the output
        out = pid.update(10.0, 0.01)
        assert abs(out) <= 1.0
    # Without anti-windup the integral would be 50; here it froze once the output saturated.
    assert pid.integral < 1.0
    # So the controller comes off saturation as soon as the error reverses.
    assert pid.update(-0.5, 0.01) < 1.0
    clamp = PID(PIDConfig(kp=0.0, ki=2.0, integral_limit=0.5))
    for _ in range(1000):
        clamp.update(1.0, 0.01)
    assert clamp.update(0.0, 0.01) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="dt"):
        pid.update(1.0, 0.0)


def test_wheel_controller_tracks_a_lagging_wheel():
    ctrl = WheelController(DRIVE)
    wheels = np.zeros(2)
    target = np.array(wheel_speeds(0.1, 0.6, DRIVE))
    for _ in range(300):  # 3 s of a first-order wheel with a 0.2 s lag and 20% less gain than expected
        command = np.array(ctrl.update(0.1, 0.6, tuple(wheels), 0.01))
        wheels += (0.01 / 0.2) * (0.8 * command - wheels)
    np.testing.assert_allclose(wheels, target, rtol=0.02)
