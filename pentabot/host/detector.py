"""Ball detector for one camera view: threshold (or background difference), blob selection by
size and shape, sub-pixel centroid from soft-weighted image moments, and a tracking window.

Speed is the point (the host's budget is < 1 ms per 640x480 frame for everything): after the
ball is found once, only a small window around its predicted position is searched; the whole
view is searched only to (re)acquire it. All heavy work is cv2 on small arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from pentabot.errors import PentabotError

DARK_FRACTION = 0.4     # "ball": a pixel darker than the background by this fraction of its level
SOFT_START = 0.15       # sub-pixel weights ramp from 0 at this contrast (fraction of the level) ...
SOFT_FULL = 0.5         # ... to 1 at this one, so edge pixels weigh by how much ball covers them


def _median_u8(a: np.ndarray) -> float:
    """Median (the upper one of an even count) of a small uint8 array: a copy partitioned in
    place (np.median costs three times as much; np.partition copies twice, through a wrapper)."""
    flat = a.flatten()   # always a copy: partitioning it leaves `a` as it was
    k = flat.size >> 1
    flat.partition(k)
    return flat[k].item()


_SOFT_TABLES: dict[tuple[float, float], np.ndarray] = {}


def soft_weight(gray: np.ndarray, start: float, span: float) -> np.ndarray:
    """The sub-pixel weight of uint8 pixels: min(max(start - gray, 0), span), saturated to
    uint8 as OpenCV does (the reference `_soft_weight_table` tabulates; tests compare them)."""
    _, capped = cv2.threshold(gray, start, 0, cv2.THRESH_TRUNC)
    # OpenCV takes a Scalar as the second operand; its stubs only list arrays
    return cv2.min(cv2.absdiff(capped, (start, 0, 0, 0)), (span, 0, 0, 0))  # pyright: ignore[reportCallIssue, reportArgumentType]


def _soft_weight_table(start: float, span: float) -> np.ndarray:
    """soft_weight of every uint8 value, for cv2.LUT: one table look-up per pixel instead of
    three OpenCV calls per frame. Cached: start and span follow the background level, a median
    of uint8 values, so a handful of tables serve a whole run."""
    key = (start, span)
    table = _SOFT_TABLES.get(key)
    if table is None:
        if len(_SOFT_TABLES) > 1024:
            _SOFT_TABLES.clear()
        table = _SOFT_TABLES[key] = soft_weight(np.arange(256, dtype=np.uint8)[None, :], start, span)
    return table


@dataclass
class Detection:
    """The ball in one view: centre (u, v) in full-image pixels, or found=False."""

    found: bool
    u_px: float = float("nan")
    v_px: float = float("nan")
    radius_px: float = float("nan")
    view: int = 0
    tracked: bool = False    # found inside the tracking window (False: full-view search)


@dataclass
class DetectorSettings:
    """Tunable settings of one view's detector."""

    radius_px: float = 0.0          # expected ball radius; 0 = unknown (accept 3..80 px)
    radius_tolerance: float = 0.45  # accept blobs whose equivalent radius is within +-45 %
    window_px: int = 0              # half-size of the tracking window (>= 1.5 radii + 6); 0 = that least one
    dark_ball: bool = True          # False: a bright ball on a dark background
    min_fill: float = 0.55          # blob area / bounding-box area (a disk fills pi/4 = 0.785)


class BallDetector:
    """Finds the ball in one view (a rectangle of the frame) of BGR frames.

    `search_region` = (x0, y0, width, height) in full-image pixels: where the ball can appear
    (the projection of the box); `background` optionally a ball-free BGR frame, then the
    detector thresholds the difference to it (robust to dark things in the scene).
    """

    def __init__(self, search_region: tuple[int, int, int, int], settings: DetectorSettings | None = None,
                 view: int = 0, background: np.ndarray | None = None) -> None:
        self.settings = settings or DetectorSettings()
        x0, y0, w, h = (int(v) for v in search_region)
        if w <= 0 or h <= 0:
            raise PentabotError(f"detector search region {search_region} is empty")
        self.region = (x0, y0, w, h)
        self.view = view
        r = self.settings.radius_px
        tol = self.settings.radius_tolerance
        self._r_min = max(2.0, r * (1 - tol)) if r > 0 else 3.0
        self._r_max = r * (1 + tol) if r > 0 else 80.0
        # The window must stay mostly background (its median is the background level: at 1.5 r + 6
        # the ball covers < 30 % of it) and hold the ball with the prediction's error (0.5 r + 6 px).
        # Smaller is faster: each of its rows is a cache and TLB miss in a frame just delivered
        # (on a virtual machine ~0.5 us a row: the first read, not the arithmetic, is the cost).
        # An unknown radius (up to 80 px) keeps a wide window.
        least = int(np.ceil(1.5 * r + 6)) if r > 0 else int(np.ceil(2 * 16.0 + 4))
        self._half = max(int(self.settings.window_px), least) if self.settings.window_px \
            else (least if r > 0 else int(np.ceil(2.5 * 16.0 + 12)))
        self._last: tuple[float, float] | None = None
        self._vel = (0.0, 0.0)
        self._bg_gray: np.ndarray | None = None
        if background is not None:
            self.set_background(background)

    def set_background(self, image: np.ndarray) -> None:
        """Use a ball-free frame as the background model (difference thresholding)."""
        x0, y0, w, h = self.region
        if image.ndim != 3 or image.shape[0] < y0 + h or image.shape[1] < x0 + w:
            raise PentabotError(f"background frame of shape {image.shape} does not cover the search region "
                                f"{self.region}; give a ball-free BGR frame from the same camera")
        self._bg_gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)

    def reset(self) -> None:
        """Forget the track: the next call searches the whole view."""
        self._last = None
        self._vel = (0.0, 0.0)

    def detect(self, image: np.ndarray) -> Detection:
        """Find the ball in this view of `image` (H, W, 3) BGR uint8."""
        if self._last is not None:
            pu = self._last[0] + self._vel[0]
            pv = self._last[1] + self._vel[1]
            det = self._search(image, self._window(pu, pv), tracked=True)
            if det.found:
                return self._keep(det)
        det = self._search(image, self.region, tracked=False)
        if det.found:
            return self._keep(det)
        self.reset()
        return det

    def _keep(self, det: Detection) -> Detection:
        if self._last is not None and det.tracked:
            self._vel = (det.u_px - self._last[0], det.v_px - self._last[1])
        else:
            self._vel = (0.0, 0.0)
        self._last = (det.u_px, det.v_px)
        return det

    def _window(self, u: float, v: float) -> tuple[int, int, int, int]:
        x0, y0, w, h = self.region
        half = self._half
        xa = int(min(max(u - half, x0), x0 + w - 1))
        ya = int(min(max(v - half, y0), y0 + h - 1))
        xb = int(min(max(u + half + 1, x0 + 1), x0 + w))
        yb = int(min(max(v + half + 1, y0 + 1), y0 + h))
        return xa, ya, xb - xa, yb - ya

    def _dark_image(self, image: np.ndarray, rect: tuple[int, int, int, int]) -> tuple[np.ndarray, float, float]:
        """(uint8 image where the ball is dark, its background level, the ball's contrast)."""
        x, y, w, h = rect
        gray = cv2.cvtColor(image[y:y + h, x:x + w], cv2.COLOR_BGR2GRAY)
        if self._bg_gray is not None:
            bg = self._bg_gray[y:y + h, x:x + w]
            level = _median_u8(bg[::4, ::4])
            contrast = level if self.settings.dark_ball else 255.0 - level
            return cv2.bitwise_not(cv2.absdiff(gray, bg)), 255.0, contrast
        if not self.settings.dark_ball:
            gray = cv2.bitwise_not(gray)
        # local background level: the median of a sparse sample (the ball is a small part of it)
        level = _median_u8(gray[::4, ::4])
        return gray, level, level

    def _search(self, image: np.ndarray, rect: tuple[int, int, int, int], tracked: bool) -> Detection:
        x, y, w, h = rect
        if w < 3 or h < 3:
            return Detection(False, view=self.view)
        gray, level, contrast = self._dark_image(image, rect)
        if contrast < 8.0:
            return Detection(False, view=self.view)
        _, mask = cv2.threshold(gray, level - DARK_FRACTION * contrast, 255, cv2.THRESH_BINARY_INV)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        best, best_score, boxes = -1, 0.0, []
        for i, c in enumerate(contours):
            bx, by, bw, bh = cv2.boundingRect(c)
            boxes.append((bx, by, bw, bh))
            if bw < 2 or bh < 2:
                continue
            area = cv2.contourArea(c) + 0.5 * len(c)   # the polygon runs through edge-pixel centres
            r_eq = math.sqrt(area / math.pi)
            fill = area / (bw * bh)
            if not (self._r_min <= r_eq <= self._r_max and fill >= self.settings.min_fill
                    and min(bw, bh) >= 0.6 * max(bw, bh)):
                continue
            if area * fill > best_score:
                best, best_score = i, area * fill
        if best < 0:
            return Detection(False, view=self.view)
        bx, by, bw, bh = boxes[best]
        # sub-pixel centre: moments of a soft weight (0 on the background, 1 inside the ball,
        # the coverage in between) over the blob's box grown by 2 px
        pad = 2
        xa, ya = max(bx - pad, 0), max(by - pad, 0)
        xb, yb = min(bx + bw + pad, w), min(by + bh + pad, h)
        # weights in uint8 steps, 0 .. (full - start): moments do not care about their scale
        start = float(math.floor(level - SOFT_START * contrast))
        span = (SOFT_FULL - SOFT_START) * contrast
        weight = cv2.LUT(gray[ya:yb, xa:xb], _soft_weight_table(start, span))
        if len(boxes) > 1 and any(i != best and ox < xb and ox + ow > xa and oy < yb and oy + oh > ya
                                  for i, (ox, oy, ow, oh) in enumerate(boxes)):
            # another blob reaches into the patch: weigh only this blob and its 2-px surround
            keep = np.zeros(weight.shape, np.uint8)
            cv2.drawContours(keep, contours, best, 1, cv2.FILLED, offset=(-xa, -ya))
            weight = cv2.multiply(weight, cv2.dilate(keep, np.ones((5, 5), np.uint8)))
        m = cv2.moments(weight)
        if m["m00"] <= 0:
            return Detection(False, view=self.view)
        u = x + xa + m["m10"] / m["m00"]
        v = y + ya + m["m01"] / m["m00"]
        radius = math.sqrt(m["m00"] / span / math.pi)
        return Detection(True, float(u), float(v), radius, self.view, tracked)


class FrameDetector:
    """One BallDetector per view of a frame (2D: one; 3D: front and mirror side view)."""

    def __init__(self, detectors: list[BallDetector], size: tuple[int, int]) -> None:
        self.detectors = detectors
        self.size = tuple(size)

    @classmethod
    def from_calibration(cls, calibration: object, window_px: int = 0, dark_ball: bool = True) -> FrameDetector:
        """Detectors for every view of a calibration (its search regions and ball radii)."""
        dets = []
        for i, view in enumerate(calibration.views):  # type: ignore[attr-defined]
            st = DetectorSettings(radius_px=view.ball_radius_px, window_px=window_px, dark_ball=dark_ball)
            dets.append(BallDetector(view.search_region, st, view=i))
        return cls(dets, calibration.image_size)  # type: ignore[attr-defined]

    def detect(self, image: np.ndarray) -> list[Detection]:
        """Detections, one per view, for a (H, W, 3) BGR frame of the calibrated size."""
        h, w = image.shape[:2]
        if (w, h) != self.size:
            raise PentabotError(f"frame is {w}x{h} but the calibration is for {self.size[0]}x{self.size[1]}; "
                                "recalibrate at this size or set the camera's size")
        return [d.detect(image) for d in self.detectors]

    def reset(self) -> None:
        for d in self.detectors:
            d.reset()
