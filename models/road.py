"""Road profiles (study section 5.3) as functions of travelled distance.

Every profile is a piecewise-linear height ``z(x)`` [m] over distance ``x`` [m]
(``x = V (t - t_start)``), stored with its running integral so the road can report the
**mean height over a communication step** exactly. A zero-order-hold consumer (the
vehicle's footprint filter) then receives the exact area of each step, which is what
matters for the nearly Dirac-like brick (2.9 ms at 80 km/h, under three 1 ms steps).

Profiles:

* ``brick``: standard brick, 0.105 m high, 0.065 m long (vertical faces);
* ``hump``: traffic hump, 0.1 m high, 0.6 m ramps, 1.4 m plateau;
* ``stochastic`` ("DAF Bricks", our reconstruction): first-order low-pass filtered
  white noise in space, corner ``n_c = 0.1 cycles/m`` (1.7 Hz at 60 km/h), standard
  deviation ``sigma`` [m]. Its displacement PSD is
  ``G(n) = 4 a sigma^2 / (a^2 + (2 pi n)^2)``, ``a = 2 pi n_c``, i.e. the ISO 8608
  ``n^-2`` slope above the corner. The study gives neither filter nor level; the
  default ``sigma = 0.0052 m`` (:data:`SIGMA_DAF_BRICKS`, also the Road FMU's default)
  was chosen so that the passive damper's RMS force on this road matches the study's
  2090 N (``scenarios/stochastic_passive.yaml``; 0.0135 m, an earlier value, gives
  about 4400 N);
* ``iso8608``: ISO 8608 class A-H, ``G_d(n) = G_d(n0) (n / n0)^-2``, ``n0 = 0.1
  cycles/m``, ``G_d(n0) = 16e-6 * 4**k m^3`` (geometric mean of class k = 0..7), made
  stationary by the same first-order filter with corner ``n_c = 0.01 cycles/m``
  (``sigma^2 = pi G_d(n0) n0^2 / (2 n_c)``);
* ``step_up`` (for the §4.7 hardware-in-the-loop comparison): the road steps up by
  ``step_height`` (default 0.05 m, :data:`STEP_UP_HEIGHT`) with a vertical face at the
  first obstacle time ``t1`` and stays up (``t2`` is not used). The study names the
  step-up road but our copy gives neither its height nor its speed; 0.05 m (half the
  hump's height) at the hump's 20 km/h is our choice. The footprint filter of the
  vehicle rounds the face, as the tyre does;
* ``csv``: a profile file with columns ``x`` [m] and ``z`` [m].

Deterministic profiles place two obstacles, reached at times ``t1`` and ``t2`` [s].
Stochastic profiles are generated in fixed chunks from a seeded
``numpy.random.Generator`` (PCG64), so the same seed gives the same road whatever the
stop time.
"""
from __future__ import annotations

import csv
import math
from bisect import bisect_right
from pathlib import Path

import numpy as np

ISO_CLASSES = "ABCDEFGH"
N0_ISO = 0.1  # [cycles/m]
DX_STOCHASTIC = 0.02  # [m] grid of generated profiles
CHUNK = 50_000  # samples per generated chunk (1 km)


def iso8608_gd0(road_class: str) -> float:
    """Geometric-mean ``G_d(n0)`` [m^3] of an ISO 8608 class ``A``..``H``."""
    c = road_class.strip().upper()
    if len(c) != 1 or c not in ISO_CLASSES:
        raise ValueError(f"iso_class: must be one of A..H, got {road_class!r}")
    return 16e-6 * 4 ** ISO_CLASSES.index(c)


class Profile:
    """Piecewise-linear profile with exact averages over intervals.

    Parameters
    ----------
    x, z : sequence of float, shape (n,)
        Non-decreasing distances [m] (repeated points make vertical faces) and heights [m].
        Outside ``[x[0], x[-1]]`` the end heights continue.
    """

    def __init__(self, x, z):
        x = [float(v) for v in x]
        z = [float(v) for v in z]
        if len(x) != len(z) or len(x) < 2:
            raise ValueError(f"profile: needs >= 2 points with equal lengths, got {len(x)} and {len(z)}")
        for i in range(len(x) - 1):
            if x[i + 1] < x[i]:
                raise ValueError(f"profile: x must be non-decreasing, x[{i}]={x[i]} > x[{i + 1}]={x[i + 1]}")
        self.x, self.z = x, z
        c = [0.0]
        for i in range(len(x) - 1):
            c.append(c[-1] + 0.5 * (z[i] + z[i + 1]) * (x[i + 1] - x[i]))
        self.c = c

    def _extend(self, x: float) -> bool:
        return False

    def height(self, x: float) -> float:
        """Height [m] at distance ``x`` [m] (right-continuous at vertical faces)."""
        while x > self.x[-1] and self._extend(x):
            pass
        xs = self.x
        if x <= xs[0]:
            return self.z[0]
        if x >= xs[-1]:
            return self.z[-1]
        i = bisect_right(xs, x) - 1
        dx = xs[i + 1] - xs[i]
        return self.z[i] + (self.z[i + 1] - self.z[i]) * (x - xs[i]) / dx

    def integral(self, x: float) -> float:
        """``int_{x[0]}^{x} z(s) ds`` [m^2], continued with the end heights."""
        while x > self.x[-1] and self._extend(x):
            pass
        xs, zs = self.x, self.z
        if x <= xs[0]:
            return zs[0] * (x - xs[0])
        if x >= xs[-1]:
            return self.c[-1] + zs[-1] * (x - xs[-1])
        i = bisect_right(xs, x) - 1
        s = x - xs[i]
        dx = xs[i + 1] - xs[i]
        return self.c[i] + zs[i] * s + 0.5 * (zs[i + 1] - zs[i]) / dx * s * s

    def integral_height(self, x: float) -> tuple[float, float]:
        """``(integral(x), height(x))`` [m^2, m] in one call (the road FMU needs both every step)."""
        return self.integral(x), self.height(x)

    def mean(self, xa: float, xb: float) -> float:
        """Mean height [m] over ``[xa, xb]``; the point height when ``xb == xa``."""
        if xb - xa <= 1e-15:
            return self.height(xb)
        return (self.integral(xb) - self.integral(xa)) / (xb - xa)


def _ar1(w: list, g: float, e: float, last: float) -> list:
    """``z[i] = g w[i] + e z[i-1]`` from ``z[-1] = last``: the same arithmetic as
    ``scipy.signal.lfilter([g], [1, -e], w, zi=[e last])`` (bit for bit), without
    importing scipy.signal (half a second of every FMU start-up)."""
    out = []
    z = last
    for x in w:
        z = g * x + e * z
        out.append(z)
    return out


class StochasticProfile(Profile):
    """First-order filtered white-noise profile on a uniform grid, extended on demand.

    Exact AR(1) discretisation: ``z[i+1] = e z[i] + sigma sqrt(1 - e^2) N(0,1)``,
    ``e = exp(-2 pi n_c dx)``; starts from a stationary sample.
    """

    def __init__(self, sigma: float, n_c: float, seed: int, dx: float = DX_STOCHASTIC, x0: float = 0.0):
        if not sigma >= 0:
            raise ValueError(f"road sigma: must be >= 0 m, got {sigma}")
        if not n_c > 0:
            raise ValueError(f"road n_c: must be > 0 cycles/m, got {n_c}")
        self.sigma, self.n_c, self.dx = sigma, n_c, dx
        self._rng = np.random.Generator(np.random.PCG64(int(seed)))
        self._e = math.exp(-2 * math.pi * n_c * dx)
        self._last = sigma * float(self._rng.standard_normal())
        self.x, self.z, self.c = [x0], [self._last], [0.0]
        self._extend(x0 + dx)

    def _extend(self, x: float) -> bool:
        w = self._rng.standard_normal(CHUNK)
        e, g = self._e, self.sigma * math.sqrt(1 - self._e**2)
        z = np.array(_ar1(w.tolist(), g, e, self._last))
        self._last = float(z[-1])
        x_start = self.x[-1]
        xs = x_start + self.dx * np.arange(1, CHUNK + 1)
        zs = np.concatenate([[self.z[-1]], z])
        inc = np.cumsum(0.5 * (zs[1:] + zs[:-1]) * self.dx) + self.c[-1]
        self.x.extend(xs.tolist())
        self.z.extend(z.tolist())
        self.c.extend(inc.tolist())
        return True

    def height(self, x: float) -> float:
        while x >= self.x[-1]:
            self._extend(x)
        if x <= self.x[0]:
            return self.z[0]
        i = int((x - self.x[0]) / self.dx)
        s = x - self.x[i]
        return self.z[i] + (self.z[i + 1] - self.z[i]) * s / self.dx

    def integral(self, x: float) -> float:
        while x >= self.x[-1]:
            self._extend(x)
        if x <= self.x[0]:
            return self.z[0] * (x - self.x[0])
        i = int((x - self.x[0]) / self.dx)
        s = x - self.x[i]
        return self.c[i] + self.z[i] * s + 0.5 * (self.z[i + 1] - self.z[i]) / self.dx * s * s

    def integral_height(self, x: float) -> tuple[float, float]:
        """:meth:`integral` and :meth:`height` at ``x`` with one segment search (the same expressions)."""
        xs = self.x
        while x >= xs[-1]:
            self._extend(x)
        if x <= xs[0]:
            return self.z[0] * (x - xs[0]), self.z[0]
        i = int((x - xs[0]) / self.dx)
        s = x - xs[i]
        zs, dx = self.z, self.dx
        z0, z1 = zs[i], zs[i + 1]
        return self.c[i] + z0 * s + 0.5 * (z1 - z0) / dx * s * s, z0 + (z1 - z0) * s / dx


def brick(x1: float, x2: float, height: float = 0.105, length: float = 0.065) -> Profile:
    """Two standard bricks starting at distances ``x1 < x2`` [m]."""
    xs, zs = [min(0.0, x1 - 1.0)], [0.0]
    for xo in (x1, x2):
        xs += [xo, xo, xo + length, xo + length]
        zs += [0.0, height, height, 0.0]
    xs.append(x2 + length + 1.0)
    zs.append(0.0)
    return Profile(xs, zs)


def hump(x1: float, x2: float, height: float = 0.1, ramp: float = 0.6, plateau: float = 1.4) -> Profile:
    """Two traffic humps starting at distances ``x1 < x2`` [m]."""
    xs, zs = [min(0.0, x1 - 1.0)], [0.0]
    for xo in (x1, x2):
        xs += [xo, xo + ramp, xo + ramp + plateau, xo + 2 * ramp + plateau]
        zs += [0.0, height, height, 0.0]
    xs.append(x2 + 2 * ramp + plateau + 1.0)
    zs.append(0.0)
    return Profile(xs, zs)


def step_up(x1: float, height: float = 0.05) -> Profile:
    """A step up by ``height`` [m] (vertical face) at distance ``x1`` [m]; the road stays up."""
    if not height > 0:
        raise ValueError(f"road step_height: must be > 0 m, got {height}")
    return Profile([min(0.0, x1 - 1.0), x1, x1, x1 + 1.0], [0.0, 0.0, height, height])


def from_csv(path: str | Path) -> Profile:
    """Profile from a CSV file with header columns ``x`` [m] and ``z`` [m]."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"road csv_file: no such file {str(path)!r}")
    xs, zs = [], []
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is None or "x" not in reader.fieldnames or "z" not in reader.fieldnames:
            raise ValueError(f"road csv_file {path}: needs header columns 'x' and 'z', got {reader.fieldnames}")
        for row_no, row in enumerate(reader, start=2):
            try:
                xs.append(float(row["x"]))
                zs.append(float(row["z"]))
            except (TypeError, ValueError):
                raise ValueError(f"road csv_file {path}:{row_no}: x and z must be numbers, got {row}") from None
    return Profile(xs, zs)


#: Height of the step-up road [m] (our choice, see the module docstring).
STEP_UP_HEIGHT = 0.05
#: Level of the stochastic road calibrated to the study's passive RMS force of 2090 N [m].
SIGMA_DAF_BRICKS = 0.0052


def make_profile(kind: str, speed: float, t1: float = 1.0, t2: float = 4.5, sigma: float = SIGMA_DAF_BRICKS,
                 n_c: float = 0.1, iso_class: str = "C", seed: int = 1, csv_file: str = "",
                 step_height: float = STEP_UP_HEIGHT) -> Profile:
    """Build a profile by name; ``t1``, ``t2`` [s] are the obstacle arrival times at ``speed`` [m/s]."""
    if not speed > 0:
        raise ValueError(f"road speed: must be > 0 m/s, got {speed}")
    if kind == "brick":
        return brick(speed * t1, speed * t2)
    if kind == "hump":
        return hump(speed * t1, speed * t2)
    if kind == "stochastic":
        return StochasticProfile(sigma, n_c, seed)
    if kind == "iso8608":
        gd0 = iso8608_gd0(iso_class)
        nc = 0.01
        return StochasticProfile(math.sqrt(math.pi * gd0 * N0_ISO**2 / (2 * nc)), nc, seed)
    if kind == "step_up":
        return step_up(speed * t1, step_height)
    if kind == "csv":
        return from_csv(csv_file)
    raise ValueError(f"road profile: must be brick, hump, step_up, stochastic, iso8608 or csv, got {kind!r}")
