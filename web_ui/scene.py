"""The dashboard's 3D view: both arms on their pulleys, the slave's wall, torque arrows, and the
operator's hand as a rotation ring at the master's pulley."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

WALL_DEG = 5.0  # the reference configuration's wall angle


def rot_z(angle_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (wxyz) for a rotation about z."""
    return (math.cos(angle_rad / 2), 0.0, 0.0, math.sin(angle_rad / 2))


class Scene:
    """The 3D scene; :meth:`move` updates it from the newest telemetry."""

    def __init__(self, server: Any, on_hand_drag: Callable[[Any], None]) -> None:
        self.server = server
        sc = self.server.scene
        sc.set_up_direction("+y")
        # both arms (pulleys at x = -0.35 and +0.35, 0.2 m long) and the wall in frame
        self.server.initial_camera.position = (0.05, 0.03, 1.05)
        self.server.initial_camera.look_at = (0.05, 0.03, 0.0)
        self.arms = {}
        for side, x, color in (("master", -0.35, (60, 120, 220)), ("slave", 0.35, (220, 70, 60))):
            sc.add_cylinder(
                f"/{side}/pulley",
                radius=0.025 * 2,
                height=0.02,
                color=(90, 90, 90),
                position=(x, 0.0, 0.0),
                wxyz=(math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0),
            )
            frame = sc.add_frame(f"/{side}/joint", show_axes=False, position=(x, 0.0, 0.0))
            sc.add_box(f"/{side}/joint/link", color=color, dimensions=(0.2, 0.02, 0.02), position=(0.1, 0.0, 0.0))
            sc.add_label(f"/{side}/label", side, position=(x, -0.08, 0.0))
            self.arms[side] = frame
        w = math.radians(WALL_DEG)
        self.wall = sc.add_box(
            "/slave/wall",
            color=(120, 120, 120),
            dimensions=(0.12, 0.005, 0.06),
            position=(0.35 + 0.2 * math.cos(w) - 0.0, 0.2 * math.sin(w) + 0.01, 0.0),
            wxyz=rot_z(w + math.pi / 2),
        )
        self.hand_ctl = sc.add_transform_controls(
            "/master/hand",
            scale=0.15,
            active_axes=(False, False, True),
            disable_sliders=True,
            disable_axes=True,
            position=(-0.35, 0.0, 0.0),
        )
        self.hand_ctl.on_update(on_hand_drag)

    def move(
        self, th_m: float, th_s: float, tau_md_hat: float, tau_sd_hat: float, tau_md: float, tau_sd: float
    ) -> None:
        self.arms["master"].wxyz = rot_z(th_m)
        self.arms["slave"].wxyz = rot_z(th_s)
        pts, cols = [], []
        for x, th, taus in (
            (-0.35, th_m, ((tau_md_hat, (30, 30, 200)), (tau_md, (150, 150, 255)))),
            (0.35, th_s, ((tau_sd_hat, (200, 30, 30)), (tau_sd, (255, 150, 150)))),
        ):
            tip = np.array([x + 0.2 * math.cos(th), 0.2 * math.sin(th), 0.0])
            tangent = np.array([-math.sin(th), math.cos(th), 0.0])
            for i, (tau, c) in enumerate(taus):
                if not math.isfinite(tau):
                    continue
                base = tip + np.array([0.0, 0.0, 0.02 * i])
                # tau_d is the load: the arrow shows the torque acting on the arm, -tau_d
                pts.append([base, base - tangent * 0.15 * tau])
                cols.append(c)
        # Viser re-sends an arrow set as a new node, so redraw only when a torque moved visibly
        # (10 mN m) and at most 5 times a second.
        key = tuple(round(v, 2) for v in (th_m, th_s, tau_md_hat, tau_sd_hat, tau_md, tau_sd) if math.isfinite(v))
        now = time.monotonic()
        if key == getattr(self, "_arrow_key", None) or now - getattr(self, "_arrow_t", 0.0) < 0.2:
            return
        self._arrow_key, self._arrow_t = key, now
        if pts:
            self.arrows_handle = self.server.scene.add_arrows(
                "/torques",
                np.array(pts, dtype=np.float32),
                np.array(cols, dtype=np.uint8),
                shaft_radius=0.004,
                head_radius=0.01,
                head_length=0.02,
            )
