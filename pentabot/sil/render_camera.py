"""Pinhole rendering of the simulator's state into camera images (2D front view; 3D front view
plus the mirror's side view in one frame, paper Fig. 4C/4F).

The renderer is the simulated rig's camera: the host's vision sees its images exactly as it
sees a real camera's. Geometry is a pinhole model with the camera 30 cm in front of the box
(paper); the 3D rig's side view is a virtual camera behind a mirror (a mirror flips the image,
so the side view is drawn flipped, as a real mirror shows it).

Internally every point is 3-D with z up: a 2D scenario's (x, y_up) is lifted to (x, 0, y_up),
the plane of motion being the plane y = 0 that the front camera looks at along +y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

CAMERA_DISTANCE_M = 0.30          # paper: camera 30 cm in front of the box
MIRROR_PATH_M = 0.36              # 3D: camera -> mirror -> box centre (longer than the direct path)
BALL_DENSITY_KG_M3 = 7500.0       # SPEC §2 default, used when the scenario gives no radius
BACKGROUND_BGR = (212.0, 206.0, 200.0)
BALL_BGR = (42.0, 40.0, 38.0)     # a dark magnet; "bright" draws a light ball on a dark backdrop
MIRROR_REFLECTANCE = 0.9


def ball_radius_m(scenario: Any) -> float:
    """The ball's radius in metres: the scenario's own value, else from its mass and density."""
    r = getattr(scenario, "ball_radius_m", None)
    if r is not None:
        return float(r)
    rho = float(getattr(scenario, "ball_density_kg_m3", BALL_DENSITY_KG_M3))
    mass = float(scenario.ball_mass_kg)
    return float((3.0 * mass / (4.0 * np.pi * rho)) ** (1.0 / 3.0))


def lift_3d(pos_m: np.ndarray) -> np.ndarray:
    """(N,2) 2D-rig points (x, y_up) -> (N,3) renderer points (x, 0, y_up); (N,3) unchanged."""
    p = np.atleast_2d(np.asarray(pos_m, dtype=float))
    if p.shape[1] == 3:
        return p
    return np.stack([p[:, 0], np.zeros(len(p)), p[:, 1]], axis=1)


@dataclass
class PinholeView:
    """One pinhole camera (real, or virtual behind the mirror) drawing into a viewport.

    `rot` maps world offsets to camera axes (right, down, forward); pixel = f * (X/Z, Y/Z) +
    principal point (full-image coordinates).
    """

    name: str
    cam_pos_m: np.ndarray          # (3,)
    rot: np.ndarray                # (3,3)
    focal_px: float
    principal_px: tuple[float, float]
    viewport: tuple[int, int, int, int]   # x0, y0, width, height in the full image
    gain: float = 1.0              # brightness factor of this view (the mirror loses a little)

    def project(self, pts_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,3) world points -> ((N,2) pixels, (N,) depth in metres)."""
        cam = (np.atleast_2d(pts_m) - self.cam_pos_m) @ self.rot.T
        z = cam[:, 2]
        uv = self.focal_px * cam[:, :2] / z[:, None] + np.asarray(self.principal_px)
        return uv, z

    def projection_matrix(self) -> np.ndarray:
        """The 3x4 matrix P with pixel ~ P @ [x, y, z, 1] (the ground truth a calibration fits)."""
        k = np.array([[self.focal_px, 0.0, self.principal_px[0]],
                      [0.0, self.focal_px, self.principal_px[1]],
                      [0.0, 0.0, 1.0]])
        return k @ np.hstack([self.rot, (-self.rot @ self.cam_pos_m)[:, None]])


@dataclass
class RigGeometry:
    """The views of one rig and the outlines drawn in them (box edges, coil bodies)."""

    dim: int
    size: tuple[int, int]                   # image width, height
    views: list[PinholeView]
    ball_radius_m: float
    box_lo_m: np.ndarray                    # (3,) inner corners of the box the ball moves in
    box_hi_m: np.ndarray
    coils: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)  # (centre, axis) 3-D


def _front_rot() -> np.ndarray:
    # looking along +y, z up: right = +x, down = -z, forward = +y
    return np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _side_rot() -> np.ndarray:
    # virtual camera behind the mirror, looking along -x; right would be +y, the mirror flips it
    return np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])


def rig_geometry(scenario: Any, size: tuple[int, int] = (640, 480)) -> RigGeometry:
    """The camera views of a scenario: 2D one front view; 3D front (left half) + mirror (right half).

    Focal lengths are chosen so that the workspace fills about half of each view's width.
    """
    w, h = int(size[0]), int(size[1])
    dim = int(scenario.dim)
    centre = lift_3d(np.asarray(scenario.workspace_center_m, dtype=float))[0]
    extent = np.asarray(scenario.workspace_size_m, dtype=float)
    r = ball_radius_m(scenario)
    # the 2D box is 20 mm deep
    half = np.array([extent[0] / 2, 0.010, extent[1] / 2]) if dim == 2 else extent / 2
    box_lo, box_hi = centre - half - r, centre + half + r
    coils = [(lift_3d(c)[0], lift_3d(a)[0]) for c, a in zip(np.asarray(scenario.coil_centers_m),
                                                              np.asarray(scenario.coil_axes), strict=True)]
    if dim == 2:
        # workspace width -> half the image width
        f = 0.5 * w * CAMERA_DISTANCE_M / extent[0]
        front = PinholeView("front", centre - np.array([0.0, CAMERA_DISTANCE_M, 0.0]), _front_rot(), f,
                            (w / 2 - 0.5, h / 2 - 0.5), (0, 0, w, h))
        return RigGeometry(2, (w, h), [front], r, box_lo, box_hi, coils)
    vw = w // 2
    f = 0.62 * vw * CAMERA_DISTANCE_M / max(extent[0], extent[1])
    front = PinholeView("front", centre - np.array([0.0, CAMERA_DISTANCE_M, 0.0]), _front_rot(), f,
                        (vw / 2 - 0.5, h / 2 - 0.5), (0, 0, vw, h))
    side = PinholeView("side", centre + np.array([MIRROR_PATH_M, 0.0, 0.0]), _side_rot(), f,
                       (vw + (w - vw) / 2 - 0.5, h / 2 - 0.5), (vw, 0, w - vw, h), MIRROR_REFLECTANCE)
    return RigGeometry(3, (w, h), [front, side], r, box_lo, box_hi, coils)


@dataclass
class RenderSettings:
    """Image-quality settings of the simulated camera."""

    noise: float = 3.0            # sensor noise, std of gray levels (0..255)
    blur: float = 0.8             # defocus blur, Gaussian sigma in pixels (0: sharp)
    lighting: float = 1.0         # overall brightness gain
    lighting_gradient: float = 0.15  # left-to-right brightness change (fraction), uneven light
    bright_ball: bool = False     # a light ball on a dark backdrop instead of a dark magnet


class Renderer:
    """Draws frames of one rig: a static backdrop, rendered once, plus the ball each frame."""

    NOISY_BACKDROPS = 8   # noise on the backdrop comes from a small bank (fresh noise near the ball)
    NOISE_FIELD_PX = 256  # side of the noise field the ball patch's noise is windowed from
    SUBPIXEL_STEPS = 32   # ball sprites per pixel of centre offset, each axis
    RADIUS_STEPS = 16     # ... and per pixel of radius
    MAX_SPRITES = 4096    # the sprite cache is emptied beyond this (~60 MB at the largest radius)

    def __init__(self, geometry: RigGeometry, settings: RenderSettings, rng: np.random.Generator) -> None:
        self.geo = geometry
        self.settings = settings
        self.rng = rng
        w, h = geometry.size
        self._light = self._lighting_map(w, h)            # (h, w) brightness factor
        self._light3 = np.repeat(self._light[..., None], 3, axis=2).astype(np.float32)
        self._sprites: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        bg_col, _ = self._colors()
        clean = self._light[..., None] * np.asarray(bg_col)[None, None, :]
        clean = self._draw_outlines(clean)
        if settings.blur > 0:
            clean = cv2.GaussianBlur(clean, (0, 0), settings.blur)
        self.backdrop = clean.astype(np.float32)          # clean, float, for compositing
        self._bank = [self._noisy(clean) for _ in range(self.NOISY_BACKDROPS if settings.noise > 0 else 1)]
        # the ball patch's sensor noise: windows of one field drawn once (a fresh draw per frame
        # cost more than the rest of the frame), at a random offset per frame
        self._noise_field = rng.normal(0.0, settings.noise, (self.NOISE_FIELD_PX, self.NOISE_FIELD_PX, 3)).astype(
            np.float32) if settings.noise > 0 else np.zeros((1, 1, 3), np.float32)
        self._views_f = [(tuple(map(float, v.cam_pos_m)), v.rot.tolist(), float(v.focal_px),
                          (float(v.principal_px[0]), float(v.principal_px[1]))) for v in geometry.views]

    def _colors(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        if self.settings.bright_ball:
            return (45.0, 42.0, 40.0), (225.0, 228.0, 230.0)
        return BACKGROUND_BGR, BALL_BGR

    def _lighting_map(self, w: int, h: int) -> np.ndarray:
        s = self.settings
        x = (np.arange(w) - w / 2) / w
        row = s.lighting * (1.0 + s.lighting_gradient * x)
        light = np.repeat(row[None, :], h, axis=0)
        for v in self.geo.views:
            x0, y0, vw, vh = v.viewport
            light[y0:y0 + vh, x0:x0 + vw] *= v.gain
        return light

    def _noisy(self, img: np.ndarray) -> np.ndarray:
        if self.settings.noise <= 0:
            return np.clip(img + 0.5, 0, 255).astype(np.uint8)
        noisy = img + self.rng.normal(0.0, self.settings.noise, img.shape)
        return np.clip(noisy + 0.5, 0, 255).astype(np.uint8)

    def _draw_outlines(self, img: np.ndarray) -> np.ndarray:
        """Box edges (faint: acrylic) and coil bodies (copper) in every view."""
        img = np.ascontiguousarray(img)
        lo, hi = self.geo.box_lo_m, self.geo.box_hi_m
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]
        shift = 4  # cv2 draws with sub-pixel coordinates in 1/16 px
        for v in self.geo.views:
            x0, y0, vw, vh = v.viewport
            sub = np.ascontiguousarray(img[y0:y0 + vh, x0:x0 + vw])
            uv, _ = v.project(corners)
            uv = uv - np.array([x0, y0])
            edge_col = tuple(float(c) * 0.78 for c in self._colors()[0])
            for i, j in edges:
                p1 = tuple(int(round(c * 16)) for c in uv[i])
                p2 = tuple(int(round(c * 16)) for c in uv[j])
                cv2.line(sub, p1, p2, edge_col, 1, cv2.LINE_AA, shift)
            for c, a in self.geo.coils:
                body = np.array([c - 0.012 * a, c + 0.012 * a])
                uvc, z = v.project(body)
                if np.any(z <= 0):
                    continue
                uvc = uvc - np.array([x0, y0])
                thick = max(1, int(round(v.focal_px * 0.022 / float(np.mean(z)))))
                p1 = tuple(int(round(q)) for q in uvc[0])
                p2 = tuple(int(round(q)) for q in uvc[1])
                cv2.line(sub, p1, p2, (40.0, 90.0, 150.0), thick, cv2.LINE_AA)
            # the mirror's frame between the two halves
            if v.name == "side":
                cv2.line(sub, (0, 0), (0, vh - 1), tuple(float(c) * 0.7 for c in self._colors()[0]), 2)
            img[y0:y0 + vh, x0:x0 + vw] = sub
        return img

    def ball_pixels(self, pos_m: np.ndarray) -> list[tuple[float, float, float]]:
        """Per view: (u, v, radius) in pixels of the ball at `pos_m` (D,)."""
        # plain floats: for one point, numpy's per-call cost is most of a frame's work
        p = [float(c) for c in np.asarray(pos_m, dtype=float).reshape(-1)]
        x, y, z = (p[0], 0.0, p[1]) if len(p) == 2 else (p[0], p[1], p[2])
        out = []
        for (cx, cy, cz), rot, f, (pu, pv) in self._views_f:
            dx, dy, dz = x - cx, y - cy, z - cz
            cam = [r0 * dx + r1 * dy + r2 * dz for r0, r1, r2 in rot]
            out.append((f * cam[0] / cam[2] + pu, f * cam[1] / cam[2] + pv, f * self.geo.ball_radius_m / cam[2]))
        return out

    def render(self, pos_m: np.ndarray | None) -> np.ndarray:
        """One BGR uint8 frame with the ball at `pos_m` (D,) metres, or no ball (None)."""
        # one generator call per frame for the backdrop and the offset into the noise field (a
        # call costs as much as the arithmetic of the whole ball patch)
        pick = int(self.rng.bit_generator.random_raw())
        img = self._bank[pick % len(self._bank)].copy()
        if pos_m is None:
            return img
        _, ball_col = self._colors()
        for v, (u, vv, rad) in zip(self.geo.views, self.ball_pixels(pos_m), strict=True):
            self._draw_ball(img, v, u, vv, rad, ball_col, noise_at=((pick >> 16) & 0xFFFF, (pick >> 32) & 0xFFFF))
        return img

    def _draw_ball(self, img: np.ndarray, view: PinholeView, u: float, v: float, rad: float,
                   ball_col: tuple[float, ...], flat: bool = False, noise_at: tuple[int, int] | None = None) -> None:
        """Composite a shaded (flat: uniform), anti-aliased disk with a sub-pixel centre into
        `img` within the view, lit by the view's lighting there. Its sensor noise is a window
        of a pre-drawn noise field at `noise_at` (drawn here when None)."""
        iu, iv = math.floor(u), math.floor(v)
        prem, keep = self._sprite(u - iu, v - iv, rad, ball_col, flat)
        margin = (prem.shape[1] - 2) // 2
        x0v, y0v, vw, vh = view.viewport
        xa, ya = iu - margin, iv - margin
        # the sprite clipped to the view
        sx, sy = max(0, x0v - xa), max(0, y0v - ya)
        ex, ey = min(prem.shape[1], x0v + vw - xa), min(prem.shape[0], y0v + vh - ya)
        if sx >= ex or sy >= ey:
            return
        prem, keep = prem[sy:ey, sx:ex], keep[sy:ey, sx:ex]
        xa, ya, xb, yb = xa + sx, ya + sy, xa + ex, ya + ey
        # same-shape (h, w, 3) operands throughout: numpy broadcasts a channel axis slowly
        out = self.backdrop[ya:yb, xa:xb] * keep
        out += prem * self._light3[ya:yb, xa:xb]
        if self.settings.noise > 0:
            out += self._noise_window(out.shape[:2], noise_at)
        np.maximum(out, 0.0, out=out)
        img[ya:yb, xa:xb] = cv2.convertScaleAbs(out)   # rounds and saturates to uint8

    def _sprite(self, fu: float, fv: float, rad: float, ball_col: tuple[float, ...],
                flat: bool) -> tuple[np.ndarray, np.ndarray]:
        """The blurred ball at sub-pixel offset (fu, fv) in [0, 1) from the pixel grid: its
        premultiplied colour before lighting and the backdrop's share (1 - coverage), both
        (h, w, 3) float32, on the grid -margin .. margin + 1 around floor(centre).

        Offsets are quantized to 1/SUBPIXEL_STEPS px and radii to 1/RADIUS_STEPS px (position
        error <= 1/64 px, far below any sensor's noise), so a run draws each sprite once: per
        frame only the compositing remains, which a 1000 fps camera needs."""
        q, qr = self.SUBPIXEL_STEPS, self.RADIUS_STEPS
        key = (round(fu * q), round(fv * q), round(rad * qr), flat, ball_col)
        hit = self._sprites.get(key)
        if hit is not None:
            return hit
        fu, fv, rad = key[0] / q, key[1] / q, key[2] / qr
        blur = self.settings.blur
        margin = int(math.ceil(rad + 2 + 3 * blur))
        # pixel offsets from the centre as a row and a column: broadcasting replaces a meshgrid
        dx = (np.arange(-margin, margin + 2, dtype=np.float32) - np.float32(fu))[None, :]
        dy = (np.arange(-margin, margin + 2, dtype=np.float32) - np.float32(fv))[:, None]
        dist = np.sqrt(dx * dx + dy * dy)
        alpha = np.clip(rad + 0.5 - dist, 0.0, 1.0)
        if flat:
            shade = np.ones_like(dist)
        else:
            # shading: darker limb, a soft highlight up-left (kept well inside the dark range)
            rn = np.clip(dist / max(rad, 1e-6), 0.0, 1.0)
            hx, hy = dx + 0.35 * rad, dy + 0.35 * rad
            highlight = np.exp(-(hx * hx + hy * hy) / (2 * (0.3 * rad) ** 2))
            shade = (1.0 - 0.35 * rn * rn) + (0.9 if not self.settings.bright_ball else 0.1) * highlight
        # premultiplied colour and coverage in one 4-channel patch: one blur for both
        patch = np.empty(alpha.shape + (4,), dtype=np.float32)
        patch[..., :3] = (shade * alpha)[..., None] * np.asarray(ball_col, dtype=np.float32)
        patch[..., 3] = alpha
        if blur > 0:
            patch = cv2.GaussianBlur(patch, (0, 0), blur)
        if len(self._sprites) >= self.MAX_SPRITES:
            self._sprites.clear()
        keep = np.repeat(1.0 - patch[..., 3:], 3, axis=2)
        sprite = self._sprites[key] = (np.ascontiguousarray(patch[..., :3]), keep)
        return sprite

    def _noise_window(self, shape: tuple[int, int], at: tuple[int, int] | None) -> np.ndarray:
        """Sensor noise for a patch: a window of the pre-drawn field (fresh draws where the
        patch is larger than the field)."""
        h, w = shape
        field_h, field_w = self._noise_field.shape[:2]
        if h > field_h or w > field_w:
            return self.rng.normal(0.0, self.settings.noise, (h, w, 3)).astype(np.float32)
        if at is None:
            at = (int(self.rng.integers(field_h)), int(self.rng.integers(field_w)))
        y, x = at[0] % (field_h - h + 1), at[1] % (field_w - w + 1)
        return self._noise_field[y:y + h, x:x + w]

    def render_marker(self, points_m: np.ndarray, dot_radius_m: float) -> np.ndarray:
        """A printed circle-grid marker: dark dots at `points_m` (N,D) in the plane of motion."""
        img = self._bank[0].copy()
        _, ball_col = self._colors()
        p = lift_3d(points_m)
        for view in self.geo.views:
            uv, z = view.project(p)
            for (u, v), depth in zip(uv, z, strict=True):
                self._draw_ball(img, view, float(u), float(v), float(view.focal_px * dot_radius_m / depth), ball_col,
                                flat=True)
        return img
