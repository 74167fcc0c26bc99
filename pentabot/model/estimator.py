"""State estimation from camera detections, shared by the simulator, the closed-loop bench and the
host (one piece of code): `VelocityEstimator`, the finite difference of successive positions
(optionally smoothed; the training envs' sensor model uses it), and `BallTracker`, the gated
alpha-beta filter the deployed pipeline runs (host and bench, `make_tracker`). Vectorized over N
tracks; the host's one track has plain-float paths with the same arithmetic."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import DTypeLike


class VelocityEstimator:
    """v_k = s v_{k-1} + (1 - s) (p_k - p_{k-1}) / (t_k - t_{k-1}), updated on new frames only.

    `smoothing` s in [0, 1): 0 is the plain finite difference. Positions in m, times in s.
    State is stored component-major (D, N) for speed with large N; `vel` and `prev_pos` are
    (N, D) views.
    """

    def __init__(self, n: int, dim: int, smoothing: float = 0.0, dtype: DTypeLike = np.float64):
        if not 0.0 <= smoothing < 1.0:
            raise ValueError(f"smoothing must be in [0, 1), got {smoothing}")
        self.smoothing = float(smoothing)
        self._prev = np.zeros((dim, n), dtype=dtype)
        self._vel = np.zeros((dim, n), dtype=dtype)
        self._fd = np.zeros((dim, n), dtype=dtype)
        self.prev_t = np.zeros(n)

    @property
    def vel(self) -> np.ndarray:
        """The current estimate (N, D), m/s (a view, updated in place)."""
        return self._vel.T

    @property
    def prev_pos(self) -> np.ndarray:
        """The last position used (N, D), m (a view)."""
        return self._prev.T

    def reset(self, idx: np.ndarray | slice | None, pos_m: np.ndarray, t_s: float | np.ndarray = 0.0,
              vel_m_s: np.ndarray | float = 0.0) -> None:
        """Start tracks `idx` (all if None) at `pos_m` (n, D) seen at `t_s` with velocity `vel_m_s`."""
        sel = slice(None) if idx is None else idx
        self._prev[:, sel] = np.asarray(pos_m).T
        self.prev_t[sel] = t_s
        self._vel[:, sel] = np.asarray(vel_m_s).T if np.ndim(vel_m_s) else vel_m_s

    def update(self, pos_m: np.ndarray, t_s: np.ndarray | float, new: np.ndarray | None = None) -> np.ndarray:
        """Feed positions (N, D) taken at `t_s`; `new` (N,) marks tracks with a new frame
        (default all). Tracks without a new frame, or with a repeated time stamp, keep their
        estimate. Returns the velocity estimate (N, D), m/s (a view reused per call)."""
        t = np.broadcast_to(np.asarray(t_s, dtype=float), self.prev_t.shape)
        dt = t - self.prev_t
        fresh = dt > 0
        if new is not None:
            fresh &= np.asarray(new, dtype=bool)
        pos_t = np.asarray(pos_m).T  # (D, N); contiguous when pos_m is a view of a (D, N) array
        np.subtract(pos_t, self._prev, out=self._fd)
        self._fd *= np.divide(1.0, np.where(fresh, dt, 1.0)).astype(self._fd.dtype)
        if self.smoothing:
            self._fd *= 1.0 - self.smoothing
            self._fd += self.smoothing * self._vel
        if fresh.all():
            self._vel[...] = self._fd
            self._prev[...] = pos_t
            self.prev_t[...] = t
        else:
            np.copyto(self._vel, self._fd, where=fresh)
            np.copyto(self._prev, pos_t, where=fresh, casting="same_kind")
            np.copyto(self.prev_t, t, where=fresh)
        return self._vel.T

    def update_one(self, pos_m: np.ndarray, t_s: float) -> np.ndarray:
        """`update` for one track (N = 1, float64), in plain floats: the same arithmetic in the
        same order, so the same bits, without numpy's per-call overhead on a few values (the
        host calls it every frame). Returns the velocity estimate (D,), m/s (a new array)."""
        if self._vel.shape[1] != 1 or self._vel.dtype != np.float64:
            return self.update(np.asarray(pos_m, float).reshape(1, -1), t_s)[0].copy()
        t = float(t_s)
        dt = t - float(self.prev_t[0])
        if not dt > 0:
            return self._vel[:, 0].copy()   # a repeated time stamp: keep the estimate
        inv = 1.0 / dt
        pos = np.asarray(pos_m, float).ravel().tolist()
        fd = [(p - q) * inv for p, q in zip(pos, self._prev[:, 0].tolist(), strict=True)]
        if self.smoothing:
            s, keep = self.smoothing, 1.0 - self.smoothing
            fd = [f * keep + s * v for f, v in zip(fd, self._vel[:, 0].tolist(), strict=True)]
        self._vel[:, 0] = fd
        self._prev[:, 0] = pos
        self.prev_t[0] = t
        return np.array(fd)


def alpha_beta_gains(tracking_index: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state Kalman gains (alpha, beta) of a constant-velocity track with white
    acceleration noise, from the tracking index lambda = sigma_a T^2 / sigma_n (Kalata 1984):
    r = (4 + l - sqrt(8 l + l^2)) / 4, alpha = 1 - r^2, beta = 2 (2 - alpha) - 4 sqrt(1 - alpha).
    lambda -> inf gives alpha -> 1, beta -> 2 (the detection taken as it comes); small lambda smooths."""
    lam = np.maximum(np.asarray(tracking_index, float), 1e-9)
    r = (4.0 + lam - np.sqrt(8.0 * lam + lam * lam)) / 4.0
    alpha = 1.0 - r * r
    beta = 2.0 * (2.0 - alpha) - 4.0 * np.sqrt(np.maximum(1.0 - alpha, 0.0))
    return alpha, beta


# median of |d3| for Gaussian noise of std 1: d3 = z_k - 3 z_k-1 + 3 z_k-2 - z_k-3 has std sqrt(20)
_D3_MEDIAN = 0.6744897501960817 * np.sqrt(20.0)


@dataclass(frozen=True)
class TrackerSettings:
    """The ball tracker's constants (BallTracker). `from_scenario` takes them from the scenario the
    host (or the controller under test) was given, never from the plant.

    noise_m: the camera noise std the tracker starts from (it then follows the measured noise,
    within [noise_min_m, noise_max_m]); accel_m_s2: std of the acceleration the track does not
    know (the controller's command plus what the model misses): it sets how much the filter
    smooths against how much it lags; gate_sigma / gate_accel_m_s2: a detection farther from the
    predicted position than gate_sigma innovation stds plus the distance an unmodelled
    acceleration of gate_accel_m_s2 covers in one frame is rejected as an outlier;
    clip_sigma: an accepted innovation moves the state by at most this many innovation stds (a
    false detection that falls inside the gate does little harm); reacquire_frames: after that
    many rejects in a row the track restarts at the detection (a real jump, or a track that was
    lost), with the velocity of the last two rejected detections; noise_rate: the log-step of the running median that
    follows the noise (per frame)."""

    frame_period_s: float
    noise_m: float = 2e-4
    accel_m_s2: float = 5.0
    gate_sigma: float = 5.0
    gate_accel_m_s2: float = 20.0
    clip_sigma: float = 3.0
    reacquire_frames: int = 3
    noise_min_m: float = 5e-5
    noise_max_m: float = 5e-3
    noise_rate: float = 0.03

    @staticmethod
    def from_scenario(scenario) -> TrackerSettings:
        """The settings of `scenario`'s camera: frame period 1/fps and its noise std."""
        cam = scenario.camera
        noise = max(float(cam.noise_m), 5e-5)
        return TrackerSettings(frame_period_s=1.0 / float(cam.fps), noise_m=noise,
                               accel_m_s2=float(getattr(cam, "tracker_accel_m_s2", 5.0)),
                               noise_min_m=min(5e-5, noise), noise_max_m=max(5e-3, noise))


class BallTracker:
    """Position and velocity of N balls from their camera detections: an alpha-beta filter (the
    steady-state Kalman filter of a constant-velocity track) whose gains follow the measured
    camera noise, with an innovation gate against false detections.

    Per new frame (time t, detection z): predict p = p + v dt (+ a dt^2 / 2, v += a dt where the
    caller knows the acceleration a that acted over the frame interval); innovation e = z - p;
    a detection with |e| beyond the gate on any axis is rejected (the prediction stands and the
    reject counter grows); after `reacquire_frames` rejects in a row the track restarts at the
    detection with zero velocity; otherwise p += alpha e, v += beta / dt e. The noise std is
    followed with a running median of the third difference of the accepted detections (which
    cancels position, velocity and constant acceleration, so a manoeuvre barely moves it), and
    alpha, beta come from it (alpha_beta_gains). Tracks without a new frame, or with a repeated
    time stamp, keep their estimate. Vectorized over N tracks (the host uses N = 1); state is
    component-major (D, N); `pos`, `vel` are (N, D) views.
    """

    def __init__(self, n: int, dim: int, settings: TrackerSettings, dtype: DTypeLike = np.float64):
        self.settings = s = settings
        self.n, self.dim = int(n), int(dim)
        self._p = np.zeros((dim, n), dtype=dtype)
        self._v = np.zeros((dim, n), dtype=dtype)
        self._hist = np.zeros((3, dim, n))  # the last three accepted detections, newest first
        self._hist_t = np.zeros((3, n))
        self.prev_t = np.zeros(n)
        self.noise_m = np.full(n, s.noise_m)
        self.rejects = np.zeros(n, dtype=np.int64)  # consecutive rejected detections
        self.rejected_total = np.zeros(n, dtype=np.int64)
        self.reacquired_total = np.zeros(n, dtype=np.int64)
        self._accepted = np.zeros(n, dtype=np.int64)  # accepted detections since the last restart
        self._rej_z = np.zeros((dim, n))  # the last rejected detection and its time (re-acquisition)
        self._rej_t = np.zeros(n)
        # update_one's copy of the one track's private state (_p, _v, _hist, _hist_t, _rej_z,
        # _rej_t) as floats; while set it is newer than those arrays (_flush_one writes it back)
        self._one: _OneTrack | None = None
        self._gain_cache: tuple[float, tuple[float, float, float]] | None = None   # _gain_terms'

    @property
    def pos(self) -> np.ndarray:
        """The filtered positions (N, D) at the latest frame's time, m (a view)."""
        self._flush_one()
        return self._p.T

    @property
    def vel(self) -> np.ndarray:
        """The filtered velocities (N, D), m/s (a view)."""
        self._flush_one()
        return self._v.T

    def _flush_one(self) -> None:
        """Write update_one's float state back into the arrays (before anything else reads them)."""
        one = self._one
        if one is None:
            return
        self._p[:, 0], self._v[:, 0] = one.p, one.v
        self._hist[:, :, 0], self._hist_t[:, 0] = one.hist, one.hist_t
        self._rej_z[:, 0], self._rej_t[0] = one.rej_z, one.rej_t
        self._one = None

    def gains(self) -> tuple[np.ndarray, np.ndarray]:
        """(alpha, beta) per track (N,) for the current noise estimate."""
        s = self.settings
        return alpha_beta_gains(s.accel_m_s2 * s.frame_period_s ** 2 / self.noise_m)

    def innovation_std_m(self) -> np.ndarray:
        """The steady-state innovation std per track (N,), m: sigma_n / sqrt(1 - alpha)."""
        return self._innovation_std(self.gains()[0])

    def _innovation_std(self, alpha: np.ndarray) -> np.ndarray:
        """innovation_std_m for the gain `alpha` of the current noise estimate (already computed)."""
        return self.noise_m / np.sqrt(np.maximum(1.0 - alpha, 1e-6))

    def gate_m(self, dt_s: np.ndarray | float | None = None) -> np.ndarray:
        """The innovation gate per track (N,), m: gate_sigma innovation stds plus the unmodelled
        acceleration's reach over `dt_s` (default one frame)."""
        s = self.settings
        dt = s.frame_period_s if dt_s is None else dt_s
        return s.gate_sigma * self.innovation_std_m() + s.gate_accel_m_s2 * np.square(dt)

    def reset(self, idx: np.ndarray | slice | None, pos_m: np.ndarray, t_s: float | np.ndarray = 0.0,
              vel_m_s: np.ndarray | float = 0.0) -> None:
        """Start tracks `idx` (all if None) at `pos_m` (n, D) seen at `t_s` with velocity `vel_m_s`."""
        self._flush_one()
        sel = slice(None) if idx is None else idx
        self._p[:, sel] = np.asarray(pos_m).T
        vel = np.asarray(vel_m_s, float)
        self._v[:, sel] = vel.T if vel.ndim == 2 else (vel[:, None] if vel.ndim == 1 else vel)
        self.prev_t[sel] = t_s
        self.rejects[sel] = 0
        self._accepted[sel] = 0
        self.noise_m[sel] = self.settings.noise_m
        self.rejected_total[sel] = 0
        self.reacquired_total[sel] = 0

    def update(self, pos_m: np.ndarray, t_s: np.ndarray | float, new: np.ndarray | None = None,
               accel_m_s2: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Feed detections (N, D) taken at `t_s`; `new` (N,) marks tracks with a new frame
        (default all); `accel_m_s2` (N, D), when known, is the acceleration that acted on each
        ball over the frame interval. Returns (pos (N, D), vel (N, D)), views of the state."""
        self._flush_one()
        s = self.settings
        t = np.broadcast_to(np.asarray(t_s, dtype=float), self.prev_t.shape)
        dt = t - self.prev_t
        fresh = dt > 0
        if new is not None:
            fresh &= np.asarray(new, dtype=bool)
        if not fresh.any():
            return self._p.T, self._v.T
        z = np.asarray(pos_m, dtype=float).T  # (D, N)
        dtf = np.where(fresh, dt, 0.0)
        p_pred = self._p + self._v * dtf
        v_pred = self._v.astype(float)
        if accel_m_s2 is not None:
            a = np.asarray(accel_m_s2, dtype=float).T
            p_pred = p_pred + 0.5 * a * dtf * dtf
            v_pred = v_pred + a * dtf
        innov = z - p_pred
        gate = s.gate_sigma * self._innovation_std(self.gains()[0]) + s.gate_accel_m_s2 * np.square(dtf)  # gate_m
        inside = np.all(np.abs(innov) <= gate, axis=0)
        accept = fresh & inside
        reject = fresh & ~inside
        self.rejects = np.where(accept, 0, np.where(reject, self.rejects + 1, self.rejects))
        self.rejected_total += reject
        restart = reject & (self.rejects >= s.reacquire_frames)
        # Noise: running median of |third difference| over consecutive accepted frames.
        self._follow_noise(z, t, accept)
        alpha, beta = self.gains()
        with np.errstate(divide="ignore", invalid="ignore"):
            kv = np.where(accept, beta / np.where(fresh, dt, 1.0), 0.0)
        ka = np.where(accept, alpha, 0.0)
        lim = s.clip_sigma * self._innovation_std(alpha)   # the noise just followed: innovation_std_m()
        used = np.clip(innov, -lim, lim)
        p_new = p_pred + ka * used
        v_new = v_pred + kv * used
        if restart.any():
            # the velocity of the last two rejected detections, when they agree with each other
            span = t - self._rej_t
            with np.errstate(divide="ignore", invalid="ignore"):
                v_rej = (z - self._rej_z) / np.where(span > 0, span, 1.0)
            ok = (span > 0) & (span <= 2.5 * s.frame_period_s)
            p_new[:, restart] = z[:, restart]
            v_new[:, restart] = np.where(ok, v_rej, 0.0)[:, restart]
            self.rejects[restart] = 0
            self._accepted[restart] = 0
            self.reacquired_total += restart
        self._rej_z[:, reject] = z[:, reject]
        self._rej_t[reject] = t[reject]
        # masked copies (the values boolean indexing would store, without gathering them)
        np.copyto(self._p, p_new, where=fresh, casting="same_kind")
        np.copyto(self._v, v_new, where=fresh, casting="same_kind")
        np.copyto(self.prev_t, t, where=fresh)
        return self._p.T, self._v.T

    def _follow_noise(self, z: np.ndarray, t: np.ndarray, accept: np.ndarray) -> None:
        s = self.settings
        if not accept.any():
            return
        h, ht = self._hist, self._hist_t
        # the third difference is valid when the four frames are evenly spaced (no drop between)
        spacing = np.stack([t - ht[0], ht[0] - ht[1], ht[1] - ht[2]])
        even = np.all(np.abs(spacing - s.frame_period_s) <= 0.25 * s.frame_period_s, axis=0)
        use = accept & even & (self._accepted >= 3)
        if use.any():
            d3 = np.abs(z - 3.0 * h[0] + 3.0 * h[1] - h[2])  # (D, N)
            q = self.noise_m * _D3_MEDIAN
            step = np.mean(np.sign(d3 - q), axis=0)
            noise = self.noise_m * np.exp(s.noise_rate * step)
            self.noise_m = np.where(use, np.clip(noise, s.noise_min_m, s.noise_max_m), self.noise_m)
        # shift the accepted tracks' history in place, oldest first (was: np.where over a concatenation)
        for i in (2, 1):
            np.copyto(h[i], h[i - 1], where=accept)
            np.copyto(ht[i], ht[i - 1], where=accept)
        np.copyto(h[0], z, where=accept)
        np.copyto(ht[0], t, where=accept)
        self._accepted += accept

    def update_one(self, pos_m: np.ndarray | list[float], t_s: float, accel_m_s2: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
        """`update` for one track (N = 1, float64) in plain floats: the same arithmetic in the same
        order (tests compare them), without numpy's per-call overhead on a few values (the host
        calls it every frame): the track's private state stays in floats between calls
        (`_one`), the gains are computed once per noise estimate. `pos_m`: (D,) or a list of D
        floats. Returns (pos (D,), vel (D,)), new arrays (views of one (2, D) array)."""
        if self.n != 1 or self._p.dtype != np.float64 or self._v.dtype != np.float64:
            a = None if accel_m_s2 is None else np.asarray(accel_m_s2, float).reshape(1, -1)
            p, v = self.update(np.asarray(pos_m, float).reshape(1, -1), float(t_s), None, a)
            return p[0].copy(), v[0].copy()
        s = self.settings
        one = self._one if self._one is not None else self._take_one()
        t = float(t_s)
        dt = t - one.prev_t
        p, v = one.p, one.v
        if not dt > 0:
            pv = np.array((p, v), float)
            return pv[0], pv[1]
        z = pos_m if type(pos_m) is list else np.asarray(pos_m, float).ravel().tolist()
        noise = one.noise
        gain = self._gain_cache
        terms = gain[1] if gain is not None and gain[0] == noise else self._gain_terms(noise)
        gate = s.gate_sigma * terms[2] + s.gate_accel_m_s2 * dt * dt
        p_pred, innov = [], []
        accept = True
        if accel_m_s2 is None:
            v_pred = v
            for pi, vi, zi in zip(p, v, z, strict=True):
                pp = pi + vi * dt
                p_pred.append(pp)
                e = zi - pp
                innov.append(e)
                accept = accept and abs(e) <= gate   # False for a NaN, as the array path's
        else:
            v_pred = []
            acc = np.asarray(accel_m_s2, float).ravel().tolist()
            for pi, vi, ai, zi in zip(p, v, acc, z, strict=True):
                pp = pi + vi * dt + 0.5 * ai * dt * dt
                p_pred.append(pp)
                v_pred.append(vi + ai * dt)
                e = zi - pp
                innov.append(e)
                accept = accept and abs(e) <= gate
        if accept:
            if one.rejects:
                one.rejects = 0
                self.rejects[0] = 0
            noise = self._follow_noise_one(one, z, t, noise)
            alpha, beta, std = self._gain_terms(noise)
            lim = s.clip_sigma * std
            kv = beta / dt
            p_new, v_new = [], []
            for pp, vp, e in zip(p_pred, v_pred, innov, strict=True):
                u = min(max(e, -lim), lim)
                p_new.append(pp + alpha * u)
                v_new.append(vp + kv * u)
        else:
            one.rejects += 1
            self.rejects[0] = one.rejects
            self.rejected_total[0] += 1
            p_new, v_new = p_pred, list(v_pred)
            if one.rejects >= s.reacquire_frames:
                span = t - one.rej_t
                ok = span > 0 and span <= 2.5 * s.frame_period_s
                p_new = z
                v_new = [(zi - ri) / span if ok else 0.0 for zi, ri in zip(z, one.rej_z, strict=True)]
                one.rejects = 0
                self.rejects[0] = 0
                one.accepted = 0
                self._accepted[0] = 0
                self.reacquired_total[0] += 1
            one.rej_z, one.rej_t = z, t
        one.p, one.v = p_new, v_new
        one.prev_t = t
        self.prev_t[0] = t
        pv = np.array((p_new, v_new), float)   # one array, two views: one numpy call, not two
        return pv[0], pv[1]

    def _take_one(self) -> _OneTrack:
        """update_one's float state from the arrays (the first call after a reset or an update)."""
        self._one = _OneTrack(self._p[:, 0].tolist(), self._v[:, 0].tolist(), self._hist[:, :, 0].tolist(),
                              self._hist_t[:, 0].tolist(), self._rej_z[:, 0].tolist(), float(self._rej_t[0]),
                              float(self.prev_t[0]), float(self.noise_m[0]), int(self.rejects[0]),
                              int(self._accepted[0]))
        return self._one

    def _gains_one(self, noise_m: float) -> tuple[float, float]:
        s = self.settings
        lam = max(s.accel_m_s2 * s.frame_period_s ** 2 / noise_m, 1e-9)
        r = (4.0 + lam - math.sqrt(8.0 * lam + lam * lam)) / 4.0
        alpha = 1.0 - r * r
        return alpha, 2.0 * (2.0 - alpha) - 4.0 * math.sqrt(max(1.0 - alpha, 0.0))

    def _gain_terms(self, noise_m: float) -> tuple[float, float, float]:
        """(alpha, beta, innovation std) of one track at the noise estimate `noise_m`: computed
        once per estimate (update_one needs them for the gate, then for the new noise, which the
        next frame's gate uses again)."""
        cache = self._gain_cache
        if cache is not None and cache[0] == noise_m:
            return cache[1]
        alpha, beta = self._gains_one(noise_m)
        terms = (alpha, beta, noise_m / math.sqrt(max(1.0 - alpha, 1e-6)))
        self._gain_cache = (noise_m, terms)
        return terms

    def _innovation_std_one(self, noise_m: float) -> float:
        return self._gain_terms(noise_m)[2]

    def _follow_noise_one(self, one: _OneTrack, z: list[float], t: float, noise_m: float) -> float:
        """_follow_noise for the one track of an accepted detection; returns the new noise std."""
        s = self.settings
        h, ht = one.hist, one.hist_t
        fp = s.frame_period_s
        tol = 0.25 * fp
        # the four frames evenly spaced (no drop between): the third difference is valid
        if one.accepted >= 3 and abs(t - ht[0] - fp) <= tol and abs(ht[0] - ht[1] - fp) <= tol \
                and abs(ht[1] - ht[2] - fp) <= tol:
            q = noise_m * _D3_MEDIAN
            total = 0.0   # the signs summed in axis order (as np.mean's pairwise sum, for D <= 8)
            for zi, a, b, c in zip(z, h[0], h[1], h[2], strict=True):
                d = abs(zi - 3.0 * a + 3.0 * b - c) - q
                total += 1.0 if d > 0 else (-1.0 if d < 0 else 0.0)
            noise_m = noise_m * math.exp(s.noise_rate * (total / len(z)))
            noise_m = min(max(noise_m, s.noise_min_m), s.noise_max_m)
            one.noise = noise_m
            self.noise_m[0] = noise_m
        one.hist = [z, h[0], h[1]]
        one.hist_t = [t, ht[0], ht[1]]
        one.accepted += 1
        self._accepted[0] = one.accepted
        return noise_m


@dataclass
class _OneTrack:
    """BallTracker.update_one's state of its one track, as floats (D values per list). The last
    four mirror the arrays, which update_one writes through (readers of prev_t, noise_m,
    rejects see them current): update_one reads the floats, a numpy scalar costs more."""

    p: list[float]
    v: list[float]
    hist: list[list[float]]   # the last three accepted detections, newest first
    hist_t: list[float]
    rej_z: list[float]
    rej_t: float
    prev_t: float
    noise: float
    rejects: int
    accepted: int


# What a controller observes: the tracker's estimate, or the raw detection and finite difference.
ESTIMATORS = ("tracker", "raw")


def estimator_kind(scenario, controller=None) -> str:
    """Which estimator feeds `controller` on `scenario`: the one a policy was trained with (its
    `trained_estimator`, from the policy file's metadata), else the scenario's camera.tracker
    setting (classical controllers, and policies exported before the key existed)."""
    trained = getattr(controller, "trained_estimator", None)
    if trained is not None:
        return str(trained)
    return "tracker" if bool(getattr(scenario.camera, "tracker", True)) else "raw"


def make_tracker(scenario, n: int = 1, controller=None) -> BallTracker | None:
    """The tracker of the deployed pipeline for `scenario` (its settings, always the scenario's),
    for N tracks, or None when raw detections and the finite-difference velocity feed the
    controller instead (`estimator_kind`). The host, the closed-loop bench and the training envs
    all build theirs here."""
    if estimator_kind(scenario, controller) != "tracker":
        return None
    return BallTracker(n, int(scenario.dim), TrackerSettings.from_scenario(scenario))
