"""Differential-drive kinematics and the PID wheel controller that turns (v, w) commands into wheel speeds."""

from __future__ import annotations

import dataclasses
import math

import numpy as np


@dataclasses.dataclass(frozen=True)
class DiffDriveConfig:
    wheel_base: float = 0.160  # metres between the wheels (TurtleBot3 burger)
    wheel_radius: float = 0.033  # metres
    max_wheel_speed: float = 7.0  # rad/s, each wheel

    def __post_init__(self) -> None:
        for name in ("wheel_base", "wheel_radius", "max_wheel_speed"):
            if getattr(self, name) <= 0:
                raise ValueError(f"DiffDriveConfig.{name} must be positive, got {getattr(self, name)}")


def wheel_speeds(v: float, w: float, cfg: DiffDriveConfig) -> tuple[float, float]:
    """Body velocity (m/s, rad/s) -> (left, right) wheel speeds in rad/s, scaled down together (same
    curvature) when either would exceed max_wheel_speed."""
    left = (v - 0.5 * w * cfg.wheel_base) / cfg.wheel_radius
    right = (v + 0.5 * w * cfg.wheel_base) / cfg.wheel_radius
    peak = max(abs(left), abs(right))
    if peak > cfg.max_wheel_speed:
        left, right = left * cfg.max_wheel_speed / peak, right * cfg.max_wheel_speed / peak
    return left, right


def body_velocity(left: float, right: float, cfg: DiffDriveConfig) -> tuple[float, float]:
    """(left, right) wheel speeds in rad/s -> body velocity (v m/s, w rad/s)."""
    return 0.5 * cfg.wheel_radius * (left + right), cfg.wheel_radius * (right - left) / cfg.wheel_base


def integrate_pose(pose, v: float, w: float, dt: float) -> np.ndarray:
    """Exact motion along the arc of constant (v, w) for dt seconds; pose (x, y, yaw)."""
    x, y, th = (float(p) for p in pose)
    if abs(w) < 1e-9:
        return np.array([x + v * dt * math.cos(th), y + v * dt * math.sin(th), th])
    th1 = th + w * dt
    r = v / w
    return np.array([x + r * (math.sin(th1) - math.sin(th)), y - r * (math.cos(th1) - math.cos(th)), wrap_angle(th1)])


def wrap_angle(a: float) -> float:
    """Angle in (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


@dataclasses.dataclass(frozen=True)
class PIDConfig:
    kp: float = 1.0
    ki: float = 0.0
    kd: float = 0.0
    output_limit: float = math.inf  # |output| <= this
    integral_limit: float = math.inf  # |ki * integral| <= this (anti-windup clamp)


class PID:
    """A PID controller with output saturation and anti-windup (the integrator freezes while the output
    saturates in the direction of the error, and its contribution is clamped)."""

    def __init__(self, cfg: PIDConfig):
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self.prev_error: float | None = None

    def update(self, error: float, dt: float, feedforward: float = 0.0) -> float:
        if dt <= 0:
            raise ValueError(f"PID.update needs dt > 0, got {dt}")
        c = self.cfg
        derivative = 0.0 if self.prev_error is None else (error - self.prev_error) / dt
        self.prev_error = error
        candidate = self.integral + error * dt
        if c.ki:
            bound = c.integral_limit / abs(c.ki)
            candidate = min(max(candidate, -bound), bound)
        unsat = feedforward + c.kp * error + c.ki * candidate + c.kd * derivative
        out = min(max(unsat, -c.output_limit), c.output_limit)
        # Conditional integration: keep the new integral unless it pushes further into saturation.
        if out == unsat or np.sign(error) != np.sign(unsat):
            self.integral = candidate
        return out


class WheelController:
    """Per-wheel PID on wheel speed with the inverse kinematics as feedforward: (v, w) -> wheel commands."""

    def __init__(self, drive: DiffDriveConfig, pid: PIDConfig | None = None):
        self.drive = drive
        pid = pid or PIDConfig(kp=0.8, ki=4.0, output_limit=drive.max_wheel_speed, integral_limit=2.0)
        self.left, self.right = PID(pid), PID(pid)

    def reset(self) -> None:
        self.left.reset()
        self.right.reset()

    def update(self, v: float, w: float, measured: tuple[float, float], dt: float) -> tuple[float, float]:
        target_l, target_r = wheel_speeds(v, w, self.drive)
        return (
            self.left.update(target_l - measured[0], dt, feedforward=target_l),
            self.right.update(target_r - measured[1], dt, feedforward=target_r),
        )
