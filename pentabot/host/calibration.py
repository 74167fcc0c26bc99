"""The camera's pixel <-> workspace mapping: fit (known ball positions, a printed circle-grid
marker, or hand-measured points), save and load (JSON, validated), and apply.

2D rig: one homography per view maps the plane of motion to pixels (exact for a pinhole
camera). 3D rig: each view (front, and the mirror's side view) has a 3x4 projection matrix;
a position is triangulated from both views by linear least squares, which fuses "x, z from
the front" and "y, z from the side" and corrects the perspective each view alone would leave.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Sequence

import numpy as np

from pentabot.config import Field, read_text, validate
from pentabot.errors import ConfigError, PentabotError

FORMAT = "pentabot-calibration"
VERSION = 1


# ------------------------------------------------------------------ fitting (normalized DLT)

def _normalizer(pts: np.ndarray) -> np.ndarray:
    """Similarity T that moves points to zero mean and RMS distance sqrt(dim) (Hartley)."""
    mean = pts.mean(axis=0)
    scale = math.sqrt(pts.shape[1]) / max(float(np.sqrt(((pts - mean) ** 2).sum(axis=1).mean())), 1e-12)
    n = pts.shape[1]
    t = np.eye(n + 1)
    t[:n, :n] *= scale
    t[:n, n] = -scale * mean
    return t


def fit_matrix(world: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """The matrix M (3 x (k+1)) with pixel ~ M @ [world, 1], k = 2 (homography) or 3 (projection).

    Needs >= 4 points in general position for k = 2, >= 6 not all on one plane for k = 3.
    """
    world = np.asarray(world, dtype=float)
    pixels = np.asarray(pixels, dtype=float)
    n, k = world.shape
    need = 4 if k == 2 else 6
    if n < need or pixels.shape != (n, 2):
        raise PentabotError(f"a calibration fit needs >= {need} point pairs with (u, v) pixels, got {n}")
    tw, tp = _normalizer(world), _normalizer(pixels)
    wh = np.hstack([world, np.ones((n, 1))]) @ tw.T
    ph = np.hstack([pixels, np.ones((n, 1))]) @ tp.T
    rows = []
    for X, (u, v, _) in zip(wh, ph, strict=True):
        z = np.zeros(k + 1)
        rows.append(np.concatenate([X, z, -u * X]))
        rows.append(np.concatenate([z, X, -v * X]))
    _, s, vt = np.linalg.svd(np.asarray(rows))
    if s[-2] < 1e-9 * s[0]:
        raise PentabotError("calibration points are degenerate (collinear or coplanar): spread them over the workspace")
    m = vt[-1].reshape(3, k + 1)
    m = np.linalg.inv(tp) @ m @ tw
    return m / np.linalg.norm(m)


def project(matrix: np.ndarray, world: np.ndarray) -> np.ndarray:
    """(N,k) world points -> (N,2) pixels through a homography (k=2) or projection (k=3)."""
    w = np.atleast_2d(np.asarray(world, dtype=float))
    h = np.hstack([w, np.ones((len(w), 1))]) @ np.asarray(matrix).T
    return h[:, :2] / h[:, 2:3]


# ------------------------------------------------------------------ the calibration

@dataclass
class ViewCalibration:
    """One view: its matrix, where the ball can appear in it, the ball's size there, the fit error."""

    name: str
    matrix: np.ndarray                        # (3,3) 2D homography or (3,4) 3D projection
    search_region: tuple[int, int, int, int]  # x0, y0, width, height in full-image pixels
    ball_radius_px: float
    rms_px: float = 0.0


@dataclass
class Calibration:
    """The pixel <-> workspace mapping of one camera for one rig (all views of its frames)."""

    dim: int
    image_size: tuple[int, int]
    views: list[ViewCalibration]
    scenario: str = ""
    method: str = ""
    _inv: np.ndarray | None = field(default=None, repr=False)   # cached inverse / stacked matrices
    _inv_rows: list[Any] = field(default_factory=list, repr=False)   # 2D: the inverse, 3D: the matrices, as floats

    def world_to_pixel(self, pos_m: np.ndarray, view: int = 0) -> np.ndarray:
        """(N,D) positions -> (N,2) pixels in one view."""
        return project(self.views[view].matrix, pos_m)

    def pixel_to_world(self, pixels: Sequence[tuple[float, float] | None]) -> np.ndarray | None:
        """Position (D,) from the ball's pixel in each view (None where a view lost it).

        2D: the inverse homography. 3D: least-squares triangulation; it needs both views.
        Returns None when the views found are not enough.
        """
        if self.dim == 2:
            if pixels[0] is None:
                return None
            if self._inv is None:
                self._inv = np.linalg.inv(self.views[0].matrix)
                self._inv_rows = self._inv.tolist()
            # plain floats: a 3x3 product is cheaper than numpy's call overhead on it (every frame)
            u, v = float(pixels[0][0]), float(pixels[0][1])
            (a, b, c), (d, e, f), (g, h, i) = self._inv_rows
            w = g * u + h * v + i
            return np.array([(a * u + b * v + c) / w, (d * u + e * v + f) / w])
        seen = [i for i, px in enumerate(pixels) if px is not None]
        if len(seen) < 2:
            return None
        if self._inv is None:
            self._inv = np.stack([v.matrix for v in self.views])      # (V, 3, 4)
            self._inv_rows = self._inv.tolist()
        return _triangulate([self._inv_rows[i] for i in seen], [pixels[i] for i in seen])

    def check_matches(self, scenario: Any, size: tuple[int, int] | None = None, where: str = "") -> None:
        """Raise a clear error when this calibration is for another rig or frame size."""
        loc = f"{where}: " if where else ""
        if int(scenario.dim) != self.dim:
            raise PentabotError(f"{loc}calibration is for a {self.dim}D rig but scenario {scenario.name!r} is "
                                f"{scenario.dim}D; run `pentabot calibrate --scenario {scenario.name}`")
        if size is not None and tuple(size) != tuple(self.image_size):
            raise PentabotError(f"{loc}calibration is for {self.image_size[0]}x{self.image_size[1]} frames, "
                                f"the camera gives {size[0]}x{size[1]}; recalibrate at this size")

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT, "version": VERSION, "dim": self.dim, "scenario": self.scenario, "method": self.method,
            "image_size": list(self.image_size),
            "views": [{"name": v.name, "matrix": v.matrix.tolist(), "search_region": list(v.search_region),
                       "ball_radius_px": v.ball_radius_px, "rms_px": v.rms_px} for v in self.views],
        }


def save_calibration(cal: Calibration, path: str | Path) -> Path:
    """Write the calibration as JSON; returns the path."""
    p = Path(path)
    if p.parent and not p.parent.exists():
        p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(cal.to_dict(), indent=2) + "\n", encoding="utf-8")
    return p


TOP_SCHEMA = {
    "format": Field(str, required=True, choices=(FORMAT,), doc="file type marker"),
    "version": Field(int, required=True, choices=(VERSION,), doc="calibration file version"),
    "dim": Field(int, required=True, choices=(2, 3), doc="2 or 3 (the rig)"),
    "scenario": Field(str, default="", doc="scenario the calibration was made for"),
    "method": Field(str, default="", doc="how it was fitted"),
    "image_size": Field(list, required=True, doc="[width, height] in pixels"),
    "views": Field(list, required=True, doc="one table per view"),
}
VIEW_SCHEMA = {
    "name": Field(str, required=True, doc="view name"),
    "matrix": Field(list, required=True, doc="3x3 homography (2D) or 3x4 projection (3D)"),
    "search_region": Field(list, required=True, doc="[x0, y0, width, height] in pixels"),
    "ball_radius_px": Field(float, required=True, min=0.5, max=1000.0, doc="ball radius in the image, px"),
    "rms_px": Field(float, default=0.0, min=0.0, doc="fit residual, px"),
}


def from_dict(data: dict[str, Any], where: str = "") -> Calibration:
    """Build a Calibration from parsed JSON, checking every field (errors name the key)."""
    cfg = validate(data, TOP_SCHEMA, where=where)
    loc = f"{where}: " if where else ""
    size = cfg["image_size"]
    if len(size) != 2 or not all(isinstance(x, int) and not isinstance(x, bool) and 16 <= x <= 8192 for x in size):
        raise ConfigError(f"{loc}'image_size' must be [width, height], integers in 16..8192, got {size!r}")
    dim = cfg["dim"]
    want_views = 1 if dim == 2 else 2
    if len(cfg["views"]) != want_views:
        raise ConfigError(f"{loc}'views' must have {want_views} entr{'y' if want_views == 1 else 'ies'} for a "
                          f"{dim}D rig, got {len(cfg['views'])}")
    views = []
    for i, raw in enumerate(cfg["views"]):
        if not isinstance(raw, dict):
            raise ConfigError(f"{loc}'views[{i}]' must be a table")
        v = validate(raw, VIEW_SCHEMA, where=where, prefix=f"views[{i}].")
        try:
            m = np.asarray(v["matrix"], dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"{loc}'views[{i}].matrix' must be a matrix of numbers") from None
        shape = (3, 3) if dim == 2 else (3, 4)
        if m.shape != shape or not np.all(np.isfinite(m)):
            raise ConfigError(f"{loc}'views[{i}].matrix' must be {shape[0]}x{shape[1]} finite numbers for a "
                              f"{dim}D rig, got shape {m.shape}")
        if np.linalg.matrix_rank(m, tol=1e-12 * float(np.abs(m).max() or 1.0)) < 3:
            raise ConfigError(f"{loc}'views[{i}].matrix' is singular: not a camera mapping; recalibrate")
        reg = v["search_region"]
        if (len(reg) != 4 or not all(isinstance(x, int) and not isinstance(x, bool) for x in reg)
                or reg[0] < 0 or reg[1] < 0 or reg[2] < 4 or reg[3] < 4
                or reg[0] + reg[2] > size[0] or reg[1] + reg[3] > size[1]):
            raise ConfigError(f"{loc}'views[{i}].search_region' must be [x0, y0, width, height] integers inside "
                              f"the {size[0]}x{size[1]} image, got {reg!r}")
        views.append(ViewCalibration(v["name"], m, tuple(reg), v["ball_radius_px"], v["rms_px"]))
    return Calibration(dim, (size[0], size[1]), views, cfg["scenario"], cfg["method"])


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration file; a missing, corrupt or invalid file is a clear PentabotError."""
    p = Path(path)
    text = read_text(p, "calibration file", f"make one with `pentabot calibrate --out {p}`")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{p}: not a calibration file (invalid JSON at line {exc.lineno}: {exc.msg}); "
                          "recalibrate with `pentabot calibrate`") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: not a calibration file (top level must be a JSON object)")
    return from_dict(data, where=str(p))


# ------------------------------------------------------------------ building one

def _box_corners(scenario: Any, margin_m: float) -> np.ndarray:
    lo = np.asarray(scenario.workspace_center_m) - np.asarray(scenario.workspace_size_m) / 2 - margin_m
    hi = np.asarray(scenario.workspace_center_m) + np.asarray(scenario.workspace_size_m) / 2 + margin_m
    d = len(lo)
    return np.array([[(hi if (i >> a) & 1 else lo)[a] for a in range(d)] for i in range(2 ** d)])


def view_from_matrix(name: str, matrix: np.ndarray, scenario: Any, image_size: tuple[int, int],
                     rms_px: float = 0.0, bounds: tuple[int, int, int, int] | None = None) -> ViewCalibration:
    """A view's calibration from its fitted matrix: search region = the workspace's projection
    (grown by three ball radii, cut to `bounds` or the image), ball radius from the scale there."""
    r_m = float(scenario.ball_radius_m)
    px = project(matrix, _box_corners(scenario, 3.0 * r_m))
    bx0, by0, bw, bh = bounds or (0, 0, image_size[0], image_size[1])
    x0 = int(max(bx0, math.floor(px[:, 0].min())))
    y0 = int(max(by0, math.floor(px[:, 1].min())))
    x1 = int(min(bx0 + bw, math.ceil(px[:, 0].max()) + 1))
    y1 = int(min(by0 + bh, math.ceil(px[:, 1].max()) + 1))
    if x1 - x0 < 4 or y1 - y0 < 4:
        raise PentabotError(
            f"view {name!r}: the workspace does not project into the image; check the camera and points"
        )
    c = np.asarray(scenario.workspace_center_m, dtype=float)
    d = len(c)
    up = np.eye(d)[d - 1] * r_m   # a ball radius up: every view sees the vertical across its image
    radius = float(np.linalg.norm(project(matrix, (c + up)[None, :])[0] - project(matrix, (c - up)[None, :])[0]) / 2)
    return ViewCalibration(name, np.asarray(matrix, dtype=float), (x0, y0, x1 - x0, y1 - y0), radius, float(rms_px))


def fit_calibration(scenario: Any, image_size: tuple[int, int], samples: list[tuple[int, np.ndarray, np.ndarray]],
                    names: Sequence[str] | None = None, method: str = "points",
                    bounds: Sequence[tuple[int, int, int, int]] | None = None) -> Calibration:
    """Fit every view from (view, world_m (N,D), pixels (N,2)) samples."""
    dim = int(scenario.dim)
    n_views = 1 if dim == 2 else 2
    names = list(names or (["front"] if dim == 2 else ["front", "side"]))
    views = []
    for i in range(n_views):
        world = np.concatenate([np.atleast_2d(w) for v, w, _ in samples if v == i] or [np.zeros((0, dim))])
        pix = np.concatenate([np.atleast_2d(p) for v, _, p in samples if v == i] or [np.zeros((0, 2))])
        if world.shape[1] != dim:
            raise PentabotError(
                f"calibration points for view {i} must have {dim} world coordinates, got {world.shape[1]}"
            )
        m = fit_matrix(world, pix)
        rms = float(np.sqrt(((project(m, world) - pix) ** 2).sum(axis=1).mean()))
        views.append(view_from_matrix(names[i], m, scenario, image_size, rms, bounds[i] if bounds else None))
    w_px, h_px = image_size
    return Calibration(dim, (int(w_px), int(h_px)), views, getattr(scenario, "name", ""), method)


def calibration_grid(scenario: Any, per_axis: int = 5, fraction: float = 1.0) -> np.ndarray:
    """(N,D) positions on a regular grid spanning `fraction` of the workspace."""
    c = np.asarray(scenario.workspace_center_m, dtype=float)
    half = np.asarray(scenario.workspace_size_m, dtype=float) / 2 * fraction
    axes = [np.linspace(c[a] - half[a], c[a] + half[a], per_axis) for a in range(len(c))]
    return np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)


def calibrate_with_balls(camera: Any, scenario: Any, per_axis: int = 5) -> Calibration:
    """Simulated rig: render the ball at known grid positions, detect it, fit every view."""
    from pentabot.host.detector import BallDetector, DetectorSettings

    views = camera.geometry.views
    dets = [BallDetector(v.viewport, DetectorSettings(), view=i) for i, v in enumerate(views)]
    samples: list[tuple[int, np.ndarray, np.ndarray]] = []
    for k, pos in enumerate(calibration_grid(scenario, per_axis)):
        frame = camera.grab(pos, k * 0.01)
        for i, d in enumerate(dets):
            d.reset()
            det = d.detect(frame.image)
            if det.found:
                samples.append((i, pos[None, :], np.array([[det.u_px, det.v_px]])))
    return fit_calibration(scenario, camera.size, samples, [v.name for v in views], "balls",
                           [v.viewport for v in views])


def marker_points(scenario: Any, rows: int, cols: int, spacing_m: float) -> np.ndarray:
    """(rows*cols, 2) world positions of a circle-grid marker centred on the 2D workspace,
    in cv2.findCirclesGrid's order (row by row from the top left as the camera sees it)."""
    c = np.asarray(scenario.workspace_center_m, dtype=float)
    xs = (np.arange(cols) - (cols - 1) / 2) * spacing_m + c[0]
    ys = c[1] + ((rows - 1) / 2 - np.arange(rows)) * spacing_m
    return np.array([[x, y] for y in ys for x in xs])


def find_marker(image: np.ndarray, rows: int, cols: int) -> np.ndarray | None:
    """The (rows*cols, 2) dot centres of a symmetric circle grid in a BGR image, or None.

    A grid of the wrong size is refused: cv2 also finds a smaller grid inside a larger one, so
    the dark dots next to the found grid are counted too.
    """
    import cv2

    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    ok, centres = cv2.findCirclesGrid(gray, (cols, rows), flags=cv2.CALIB_CB_SYMMETRIC_GRID)
    if not ok:
        return None
    pts = centres.reshape(-1, 2).astype(float)
    spacing = float(np.median(np.linalg.norm(np.diff(pts.reshape(rows, cols, 2), axis=1), axis=2)))
    _, mask = cv2.threshold(gray, 0.6 * float(np.median(gray)), 255, cv2.THRESH_BINARY_INV)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    lo, hi = pts.min(axis=0) - 1.25 * spacing, pts.max(axis=0) + 1.25 * spacing
    n_near = 0
    for c in contours:
        m = cv2.moments(c)
        if m["m00"] > 4:
            q = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])
            n_near += bool(np.all(q >= lo) and np.all(q <= hi))
    if n_near > rows * cols:
        raise PentabotError(f"the marker in view has more dots than {rows}x{cols}: set --marker-rows/--marker-cols "
                            "to the printed grid")
    return pts


def calibrate_with_marker(image: np.ndarray, scenario: Any, rows: int = 5, cols: int = 7,
                          spacing_m: float = 0.008) -> Calibration:
    """2D rig: fit the homography from an image of a printed circle grid held in the plane of
    motion, centred on the workspace centre, rows horizontal."""
    if int(scenario.dim) != 2:
        raise PentabotError("marker calibration is for the 2D rig (one plane); for 3D use --method balls "
                            "(simulated camera) or --method points with measured points")
    pix = find_marker(image, rows, cols)
    if pix is None:
        raise PentabotError(f"no {rows}x{cols} circle grid found in the image: check the marker is in view, "
                            "in focus, and --marker-rows/--marker-cols match it")
    world = marker_points(scenario, rows, cols, spacing_m)
    # a symmetric grid is found up to a half turn: the camera is upright, so world +x is image +u
    if (pix[-1, 0] - pix[0, 0]) * (world[-1, 0] - world[0, 0]) < 0:
        pix = pix[::-1]
    h, w = image.shape[:2]
    return fit_calibration(scenario, (w, h), [(0, world, pix)], ["front"], "marker")


def load_points(path: str | Path, dim: int) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Hand-measured points: JSON {"points": [{"view": 0, "pixel": [u, v], "world_m": [...]}, ...]}."""
    p = Path(path)
    text = read_text(p, "points file")
    try:
        data = json.loads(text)
        pts = data["points"]
        out = [(int(q.get("view", 0)), np.asarray(q["world_m"], dtype=float)[None, :],
                np.asarray(q["pixel"], dtype=float)[None, :]) for q in pts]
    except (json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigError(f"{p}: expected {{\"points\": [{{\"view\": 0, \"pixel\": [u, v], \"world_m\": [..]}}]}} "
                          f"({type(exc).__name__}: {exc})") from None
    for i, (_, w, px) in enumerate(out):
        if w.shape != (1, dim) or px.shape != (1, 2):
            raise ConfigError(f"{p}: points[{i}] needs world_m with {dim} numbers and pixel with 2")
    return out


def triangulate_reference(matrices: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Least-squares triangulation with numpy (the reference `_triangulate` is tested against):
    matrices (V, 3, 4), pixels uv (V, 2) -> X (3,). Per view u (P3 . X) - P1 . X = 0 and
    v (P3 . X) - P2 . X = 0, X = (x, y, z, 1), solved through the normal equations."""
    a = (uv[:, :, None] * matrices[:, 2:3, :] - matrices[:, :2, :]).reshape(-1, 4)
    m = a[:, :3]
    return np.linalg.solve(m.T @ m, -m.T @ a[:, 3])


def _triangulate(matrices: list[list[list[float]]], pixels: list[Any]) -> np.ndarray:
    """triangulate_reference in plain floats (every frame of the 3D rig: numpy's call overhead
    on 4x4 arrays was most of the estimation stage): the same normal equations, solved by
    Cramer's rule (3x3, well conditioned for two cameras at an angle)."""
    n00 = n01 = n02 = n11 = n12 = n22 = b0 = b1 = b2 = 0.0
    for (p1, p2, p3), px in zip(matrices, pixels, strict=True):
        for q, c in ((p1, float(px[0])), (p2, float(px[1]))):
            m0, m1, m2, m3 = c * p3[0] - q[0], c * p3[1] - q[1], c * p3[2] - q[2], c * p3[3] - q[3]
            n00 += m0 * m0
            n01 += m0 * m1
            n02 += m0 * m2
            n11 += m1 * m1
            n12 += m1 * m2
            n22 += m2 * m2
            b0 -= m0 * m3
            b1 -= m1 * m3
            b2 -= m2 * m3
    c00 = n11 * n22 - n12 * n12
    c01 = n02 * n12 - n01 * n22
    c02 = n01 * n12 - n02 * n11
    det = n00 * c00 + n01 * c01 + n02 * c02
    if det == 0.0 or not math.isfinite(det):
        raise np.linalg.LinAlgError("singular triangulation (the views' rays are parallel)")
    x = (b0 * c00 + b1 * c01 + b2 * c02) / det
    y = (b0 * c01 + b1 * (n00 * n22 - n02 * n02) + b2 * (n01 * n02 - n00 * n12)) / det
    z = (b0 * c02 + b1 * (n01 * n02 - n00 * n12) + b2 * (n00 * n11 - n01 * n01)) / det
    return np.array([x, y, z])
