"""Filters the simulation handler fuses perception with (positions in mm, time in s).

Perception states its noise (the standard deviation of one position reading, per axis); the
filters' gains follow from it, so the same handler serves a 1 mm depth camera and 12 mm
fingertips without retuning:

* :class:`Track` - a position that a hand moves (a box, the midpoint of a pinch), resting or
  in motion: per axis, two Kalman filters (at rest; constant velocity, the hand's
  acceleration as the process noise) mixed as an interacting multiple model.
* :class:`Rest` - where a mover rests now (a held object put down): the mean of the readings
  since it last moved, found by Bayesian online changepoint detection over its position as a
  whole, so that a run of stray readings along one axis is not taken for a move.
* :class:`Fusion` - the belief of a free object seen again: a Kalman update of the
  simulator's pose towards the reading, whose variance grows while physics alone moves it;
  a reading too far to be noise (a Mahalanobis gate) is a real move, and is taken as it is.
* :class:`ContactTest` - whether a fingertip touches an object, from a sequence of noisy signed
  distances: a two-sided sequential probability ratio test, clamped so that it also works as
  a detector with hysteresis (it flips only on strong evidence either way).
"""

from __future__ import annotations

import math

import numpy as np

from dsr.rtmath import Array

__all__ = ["ContactTest", "Fusion", "Rest", "Track", "ema_noise"]


def ema_noise(sigma: float, ema: float) -> float:
    """The noise per axis of readings of noise ``sigma`` after an EMA that gives a new one the
    weight ``ema``: it keeps ``ema / (2 - ema)`` of their variance."""
    return float(sigma * math.sqrt(ema / (2.0 - ema)))


class Track:
    """A position followed through noisy readings (``sigma_mm`` per axis) of something a hand
    moves, which either rests or moves with accelerations of about ``accel_mm_s2``: per axis,
    an interacting-multiple-model filter of two Kalman filters, one for each, mixed by how
    well each explains the readings. At rest the readings are averaged (the resting model
    drifts by ``rest_mm_s``); in motion the constant-velocity model keeps up without the lag
    of an average; the switch between them needs no threshold. Axes are independent: a hand
    lowering an object onto the table rests along the table while it moves down."""

    STAY = 0.99  # the chance that an axis keeps resting or moving from one reading to the next
    # (a hand rests or moves for about 5 s at 20 readings a second: a pick, a carry, a place)

    def __init__(
        self, position: Array, sigma_mm: float, accel_mm_s2: float, rest_mm_s: float = 0.5
    ) -> None:
        if sigma_mm < 0 or accel_mm_s2 <= 0 or rest_mm_s < 0:
            raise ValueError("need sigma_mm >= 0, accel_mm_s2 > 0 and rest_mm_s >= 0")
        self.r = sigma_mm**2
        self.accel2, self.rest2 = accel_mm_s2**2, rest_mm_s**2
        # per model (resting, moving): the state (axis, [position, velocity]), the covariance
        # (axis, 2, 2) and each axis's probability of the model
        pos = np.asarray(position, float)
        self.x = np.zeros((2, 3, 2))
        self.x[:, :, 0] = pos
        self.p = np.zeros((2, 3, 2, 2))
        self.p[:, :, 0, 0] = self.r
        self.p[1, :, 1, 1] = (10.0 * accel_mm_s2) ** 2
        self.mu = np.full((2, 3), 0.5)
        self._dt = 0.0

    @property
    def position(self) -> Array:
        return np.asarray((self.mu * self.x[:, :, 0]).sum(axis=0))

    @property
    def resting(self) -> Array:
        """Per axis, the probability that the mover rests along it."""
        return np.array(self.mu[0], dtype=float)

    def predict(self, dt: float) -> None:
        self._dt += dt

    def update(self, z: Array) -> None:
        """A reading, ``dt`` (the sum of :meth:`predict`'s since the last one) after it."""
        dt, self._dt = self._dt, 0.0
        z = np.asarray(z, float)
        if self.r <= 0.0:  # exact readings: nothing to filter
            if dt > 0:
                self.x[:, :, 1] = (z - self.x[:, :, 0]) / dt
            self.x[:, :, 0] = z
            return
        stay, switch = self.STAY, 1.0 - self.STAY
        c = np.stack(
            [stay * self.mu[0] + switch * self.mu[1], switch * self.mu[0] + stay * self.mu[1]]
        )
        fs = np.array([[[1.0, 0.0], [0.0, 0.0]], [[1.0, dt], [0.0, 1.0]]])
        g = np.array([dt * dt / 2.0, dt])
        qs = np.array([np.diag([self.rest2 * dt, 0.0]), self.accel2 * np.outer(g, g)])
        likes = np.empty((2, 3))
        new_x, new_p = np.empty_like(self.x), np.empty_like(self.p)
        for j in range(2):
            w = np.stack([(stay if i == j else switch) * self.mu[i] for i in range(2)])
            w /= np.maximum(c[j], 1e-300)  # (model i into j, per axis)
            xj = (w[:, :, None] * self.x).sum(axis=0)
            d = self.x - xj  # (2, 3, 2)
            pj = (w[:, :, None, None] * (self.p + d[..., :, None] * d[..., None, :])).sum(axis=0)
            x = xj @ fs[j].T
            p = fs[j] @ pj @ fs[j].T + qs[j]
            s = p[:, 0, 0] + self.r
            nu = z - x[:, 0]
            likes[j] = np.exp(-(nu * nu) / (2 * s)) / np.sqrt(2 * math.pi * s)
            k = p[:, :, 0] / s[:, None]
            new_x[j] = x + k * nu[:, None]
            new_p[j] = p - k[:, :, None] * p[:, 0, None, :]
        self.x, self.p = new_x, new_p
        mu = likes * c
        total = mu.sum(axis=0)
        ok = (total > 0) & np.isfinite(total)
        self.mu = np.where(ok, mu / np.where(ok, total, 1.0), c)


class Rest:
    """Where a mover rests now, from readings of its position (any number of axes, taken
    together) with noise ``sigma_mm`` per axis: Bayesian online changepoint detection (Adams
    and MacKay, 2007).

    The readings fall into segments in which the mover stays put. A segment ends with the
    chance ``hazard`` at each reading (the :class:`Track`'s ``1 - STAY``), and the next one
    starts about ``move_mm`` away, in any direction (a hand's move between two rests). The
    posterior over the current segment's length (its run) weighs each run by how well the
    mean of its readings predicted each new one; :attr:`position` is the mean of the most
    probable run. A move must explain the readings better on every axis together than the
    rest does, less what placing a new rest anywhere within ``move_mm`` costs on each: a few
    readings in a row that stray along one axis are kept as noise, while a real move (a carry,
    tens of mm) is taken within a reading or two. Runs longer than ``max_run`` readings are
    merged with it (their mean is that of the last ``max_run``).

    :meth:`since` looks back: where the mover rested at an earlier reading, judged with the
    readings that came after it."""

    def __init__(
        self,
        position: Array,
        sigma_mm: float,
        move_mm: float = 100.0,
        hazard: float = 1.0 - Track.STAY,
        max_run: int = 400,
    ) -> None:
        if sigma_mm < 0 or move_mm <= 0 or not 0.0 < hazard < 1.0 or max_run < 1:
            raise ValueError("need sigma_mm >= 0, move_mm > 0, 0 < hazard < 1 and max_run >= 1")
        self.r = sigma_mm**2
        self.move2 = move_mm**2
        self.log_stay, self.log_move = math.log1p(-hazard), math.log(hazard)
        self.max_run = max_run
        start = np.asarray(position, float).ravel()
        self._start = start.copy()
        self._z = np.zeros((0, len(start)))  # readings, newest first
        self._log_p = np.zeros(0)  # log P(run = k + 1 readings)
        self.count = 0  # readings taken

    def _run(self) -> int:
        return int(np.argmax(self._log_p)) + 1 if len(self._z) else 0

    @property
    def position(self) -> Array:
        n = self._run()
        return self._start.copy() if n == 0 else np.asarray(self._z[:n].mean(axis=0))

    def since(self, count: int) -> Array | None:
        """Where the mover rests now if it has rested since reading number ``count`` (the
        most probable run holds that reading and every one after it), else None: it moved
        since then, and the rest it had then is not this one."""
        return self.position if self._run() >= self.count - count + 1 else None

    def update(self, z: Array) -> None:
        z = np.asarray(z, float).reshape(1, -1)
        if len(self._z) and self.r > 0.0:
            n = np.arange(1, len(self._z) + 1)[:, None]
            means = np.cumsum(self._z, axis=0) / n
            grow = self._log_p + self.log_stay + _log_normal(z, means, self.r * (1 + 1 / n))
            new = self.log_move + _log_normal(z, self.position[None, :], self.move2 + self.r)
            log_p = np.concatenate([new, grow])
            log_p -= np.logaddexp.reduce(log_p)
        else:  # the first reading, or exact ones: a run of this reading alone
            log_p = np.zeros(1)
            self._z = self._z[:0]
        self._z = np.concatenate([z, self._z])
        self.count += 1
        if len(self._z) > self.max_run:
            log_p[-2] = np.logaddexp(log_p[-2], log_p[-1])
            log_p, self._z = log_p[:-1], self._z[:-1]
        self._log_p = log_p


def _log_normal(x: Array, mean: Array, var: Array | float) -> Array:
    """The log density of ``x`` (1, d) under independent normals, summed over the d axes."""
    return np.asarray((-0.5 * ((x - mean) ** 2 / var + np.log(2.0 * math.pi * var))).sum(axis=1))


class Fusion:
    """The simulator's belief of a free object's position, fused with new readings.

    ``sigma_mm``: a reading's noise per axis; ``drift_mm_s``: how fast physics alone may take
    the object from where it was seen (the growth of the belief's uncertainty); ``gate``: the
    innovation's length, in standard deviations per axis, that makes a reading a real move
    (4: a 3D Gaussian innovation stays inside it 99.9 % of the time)."""

    def __init__(self, sigma_mm: float, drift_mm_s: float = 2.0, gate: float = 4.0) -> None:
        if sigma_mm < 0 or drift_mm_s < 0 or gate <= 0:
            raise ValueError("need sigma_mm >= 0, drift_mm_s >= 0 and gate > 0")
        self.r = sigma_mm**2
        self.drift = drift_mm_s**2
        self.gate = gate
        self.var = self.r  # the belief starts as one reading

    def gain(self, innovation_mm: float, dt: float) -> float:
        """The share of ``innovation_mm`` (reading minus belief) to move the belief by, ``dt``
        after the last reading: 1 for a real move (or exact readings)."""
        self.var += self.drift * dt
        s = self.var + self.r
        if self.r <= 0.0 or innovation_mm > self.gate * math.sqrt(s):
            self.var = self.r
            return 1.0
        k = self.var / s
        self.var *= 1.0 - k
        return k


class ContactTest:
    """Whether a fingertip touches an object, from signed distances (mm, negative: overlap)
    with noise ``sigma_mm``.

    ``now``: the last reading overlaps. ``touching``: a contact held with hysteresis - it
    starts with an overlapping reading (or :meth:`engage`) and ends only when a CUSUM of the
    evidence against it reaches ``off``. Each reading adds the log-likelihood ratio of "apart
    by ``sigma_mm``" against "overlapping by ``sigma_mm``" (``2 d / sigma``, capped at 6), so
    a held contact rides through the flicker of noisy readings and is let go after one or two
    clearly distant ones; exact readings (``sigma_mm`` 0) end it at once."""

    def __init__(self, sigma_mm: float, off: float = math.log(99.0)) -> None:
        if sigma_mm < 0 or off <= 0:
            raise ValueError("need sigma_mm >= 0 and off > 0")
        self.sigma = sigma_mm
        self.off = off
        self.against = 0.0
        self.now = False
        self.touching = False
        self.distance: float | None = None  # the last reading (None: farther than looked)

    def engage(self) -> None:
        """Hold the contact from now on (a grasp began)."""
        self.touching, self.against = True, 0.0

    def read(self, distance_mm: float | None) -> bool:
        """One reading (None: farther than the caller looked); ``now`` after it."""
        self.distance = distance_mm
        self.now = distance_mm is not None and distance_mm <= 0.0
        if self.now:
            self.touching, self.against = True, 0.0
        elif self.touching:
            if self.sigma <= 0.0:
                self.touching = False
            else:
                step = 6.0 if distance_mm is None else min(6.0, 2.0 * distance_mm / self.sigma)
                self.against = max(0.0, self.against + step)
                self.touching = self.against < self.off
        return self.now
