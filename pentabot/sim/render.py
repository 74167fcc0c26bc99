"""A small rgb_array picture of a rig: coils (coloured by current), workspace box, target and
ball. 2D: the vertical plane; 3D: front (x-z) and side (y-z) views side by side."""

from __future__ import annotations

import numpy as np

from pentabot.model.scenario import Scenario

PANEL_PX = 240


def _panel(scenario: Scenario, axes: tuple[int, int], pos_m: np.ndarray, target_m: np.ndarray,
           current_a: np.ndarray) -> np.ndarray:
    import cv2

    img = np.full((PANEL_PX, PANEL_PX, 3), 250, dtype=np.uint8)
    pts = np.vstack(
        [scenario.coil_centers_m[:, axes], scenario.workspace_lo_m[list(axes)], scenario.workspace_hi_m[list(axes)]]
    )
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = float(np.max(hi - lo)) * 1.25 + 1e-3
    mid = 0.5 * (lo + hi)
    scale = PANEL_PX / span

    def px(p: np.ndarray) -> tuple[int, int]:
        u = (p[0] - mid[0]) * scale + PANEL_PX / 2
        v = PANEL_PX / 2 - (p[1] - mid[1]) * scale  # up is up
        return int(round(u)), int(round(v))

    cv2.rectangle(
        img, px(scenario.workspace_lo_m[list(axes)]), px(scenario.workspace_hi_m[list(axes)]), (150, 150, 150), 1
    )
    limit = max(scenario.current_limit_a, 1e-9)
    for c, n, i_a in zip(scenario.coil_centers_m, scenario.coil_axes, current_a, strict=True):
        level = int(min(abs(i_a) / limit, 1.0) * 200)
        colour = (230, 230 - level, 230 - level) if i_a >= 0 else (230 - level, 230 - level, 230)
        centre = px(c[list(axes)])
        cv2.circle(img, centre, max(3, int(scenario.keepout_radius_m * scale * 0.6)), colour, -1)
        cv2.circle(img, centre, max(3, int(scenario.keepout_radius_m * scale * 0.6)), (60, 60, 60), 1)
        tip = px(c[list(axes)] + n[list(axes)] * scenario.keepout_radius_m)
        cv2.line(img, centre, tip, (60, 60, 60), 1)
    t = px(target_m[list(axes)])
    cv2.drawMarker(img, t, (0, 160, 0), cv2.MARKER_CROSS, 10, 2)
    cv2.circle(img, px(pos_m[list(axes)]), max(2, int(scenario.ball_radius_m * scale)), (30, 30, 30), -1)
    return img


def render_rgb(scenario: Scenario, pos_m: np.ndarray, target_m: np.ndarray, current_a: np.ndarray) -> np.ndarray:
    """An RGB image (H, W, 3) uint8 of one rig's state."""
    pos, tgt, cur = (np.asarray(x, dtype=float) for x in (pos_m, target_m, current_a))
    if scenario.dim == 2:
        return _panel(scenario, (0, 1), pos, tgt, cur)
    return np.concatenate([_panel(scenario, (0, 2), pos, tgt, cur), _panel(scenario, (1, 2), pos, tgt, cur)], axis=1)
