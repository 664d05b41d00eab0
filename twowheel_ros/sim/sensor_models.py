"""
Sensor models of the simulator: wheel encoders and the SCA3000 accelerometer.

Each realism (quantisation, low-pass, noise, saturation) can be switched off for an
ideal sensor. Noise comes from a numpy Generator handed in by the caller, so a
seeded simulator repeats bit for bit.
"""

import math

from twowheel_ros.devices.sca3000 import variants
from twowheel_ros.devices.sca3000.variants import COUNT_MAX
from twowheel_ros.devices.sca3000.variants import COUNT_MIN
from twowheel_ros.model import kinematics

# Normal draws fetched from the Generator at a time: one call per block instead of one
# per sample (a small-array Generator call costs microseconds).
_NOISE_BLOCK = 3 * 512


def specific_force_xz(sdd_m_s2, theta_rad, theta_rate, theta_acc, height_m, gravity):
    """
    Return the body-frame specific force (f_x, f_z) at height_m on the body, m/s^2.

    doc/model.md: a_x = s'' + r (th'' cos th - th'^2 sin th),
    a_z = -r (th'' sin th + th'^2 cos th), f_x = a_x cos th - (a_z + g) sin th,
    f_z = a_x sin th + (a_z + g) cos th.
    """
    s = math.sin(theta_rad)
    c = math.cos(theta_rad)
    ax = sdd_m_s2 + height_m * (theta_acc * c - theta_rate * theta_rate * s)
    az = -height_m * (theta_acc * s + theta_rate * theta_rate * c) + gravity
    return ax * c - az * s, ax * s + az * c


def mounted_specific_force(f_xyz, pitch_rad, offsets_mps2, scales=(1.0, 1.0, 1.0)):
    """
    Return what an accelerometer pitched by pitch_rad on the body reads, m/s^2.

    The sensor frame is the body frame turned by pitch_rad about +y (the sense of the
    tilt), so it reads the body-frame specific force f_xyz as a body tilted that much
    further would, times a scale per sensor axis (`scales`, x, y, z: 1 is the part's
    nominal sensitivity), plus a bias per sensor axis (`offsets_mps2`, x, y, z).
    """
    fx, fy, fz = f_xyz
    s = math.sin(pitch_rad)
    c = math.cos(pitch_rad)
    return (scales[0] * (fx * c - fz * s) + offsets_mps2[0],
            scales[1] * fy + offsets_mps2[1],
            scales[2] * (fx * s + fz * c) + offsets_mps2[2])


class EncoderModel:
    """
    An incremental encoder on the relative wheel angle alpha = d - theta.

    With `quantise` the count is the whole number of edges passed since zero
    (floor of alpha * counts_per_rev / 2 pi); off, the exact fractional count.
    """

    def __init__(self, counts_per_rev, quantise=True):
        """Create an encoder with the given resolution."""
        if isinstance(counts_per_rev, bool) or int(counts_per_rev) != counts_per_rev \
                or counts_per_rev <= 0:
            raise ValueError(f'encoder counts_per_rev must be a positive integer, '
                             f'got {counts_per_rev!r}')
        self.counts_per_rev = int(counts_per_rev)
        self.quantise = bool(quantise)
        self._scale = kinematics.encoder_counts_per_rad(self.counts_per_rev)

    def counts(self, alpha_rad):
        """Return the count for relative angle alpha_rad (int, or float when ideal)."""
        value = alpha_rad * self._scale
        if self.quantise:
            return math.floor(value)
        return value

    def angle_rad(self, counts):
        """Return the angle a count stands for, rad."""
        return counts / self._scale


class AccelerometerModel:
    """
    The SCA3000 on the body: low-pass, noise, 13-bit quantisation and saturation.

    `lowpass_step(f, dt_s)` runs the first-order low-pass at the variant's bandwidth every
    physics step; `sample()` reads the output: the filtered specific force in counts
    (counts/g of the variant), plus Gaussian noise of `noise_counts` rms per axis
    (drawn from `rng` in blocks, so the same seed and calls give the same codes),
    rounded to integer codes and clamped to the 13-bit range. `update` does both (the
    contract of doc/architecture.md). With `ideal` every realism is off: the output is
    the exact specific force in (fractional) counts.
    """

    def __init__(self, variant, noise_counts, rng, ideal=False, lowpass=True, noise=True,
                 quantise=True, saturate=True, gravity=9.81):
        """Create a sensor of `variant` drawing noise from numpy Generator `rng`."""
        part = variants.variant(str(variant))
        noise_counts = float(noise_counts)
        if not (math.isfinite(noise_counts) and noise_counts >= 0.0):
            raise ValueError(f'accelerometer noise_counts must be >= 0, got {noise_counts}')
        if rng is None and noise and not ideal and noise_counts > 0.0:
            raise ValueError('accelerometer noise needs a numpy Generator (rng)')
        self.variant = part.name
        self.counts_per_g = part.counts_per_g
        self.bandwidth_hz = part.bandwidth_hz
        self.noise_counts = noise_counts
        self.rng = rng
        self.lowpass = bool(lowpass) and not ideal
        self.noise = bool(noise) and not ideal and noise_counts > 0.0
        self.quantise = bool(quantise) and not ideal
        self.saturate = bool(saturate) and not ideal
        self._scale = self.counts_per_g / gravity
        self._state = None
        self._alpha_dt = None
        self._alpha = 1.0
        self._noise_buf = ()
        self._noise_pos = 0

    def reset(self, f_xyz=None):
        """Reset the low-pass: settled at f_xyz (m/s^2), or, with None, at the next input."""
        self._state = None if f_xyz is None else tuple(float(v) for v in f_xyz)

    def lowpass_step(self, f_xyz, dt_s):
        """Advance the low-pass by dt_s with specific force f_xyz (m/s^2) held over it."""
        fx, fy, fz = f_xyz
        state = self._state
        if state is None or not self.lowpass:
            self._state = (fx, fy, fz)
            return
        if dt_s != self._alpha_dt:
            # Exact discretisation of the first-order lag for a held input.
            self._alpha = 1.0 - math.exp(-2.0 * math.pi * self.bandwidth_hz * dt_s)
            self._alpha_dt = dt_s
        a = self._alpha
        self._state = (state[0] + a * (fx - state[0]), state[1] + a * (fy - state[1]),
                       state[2] + a * (fz - state[2]))

    @property
    def filtered_mps2(self):
        """Return the low-passed specific force (m/s^2), before noise and quantisation."""
        return self._state if self._state is not None else (0.0, 0.0, 0.0)

    def sample(self):
        """Return the output codes (cx, cy, cz) for the present filtered input."""
        scale = self._scale
        state = self._state
        if state is None:
            x = y = z = 0.0
        else:
            x = state[0] * scale
            y = state[1] * scale
            z = state[2] * scale
        if self.noise:
            pos = self._noise_pos
            if pos + 3 > len(self._noise_buf):
                self._noise_buf = self.rng.standard_normal(_NOISE_BLOCK).tolist()
                pos = 0
            n = self._noise_buf
            sigma = self.noise_counts
            x += sigma * n[pos]
            y += sigma * n[pos + 1]
            z += sigma * n[pos + 2]
            self._noise_pos = pos + 3
        if self.quantise:
            # round() of a float already returns an int (ties to even).
            x = round(x)
            y = round(y)
            z = round(z)
        if self.saturate:
            lo = COUNT_MIN
            hi = COUNT_MAX
            x = lo if x < lo else (hi if x > hi else x)
            y = lo if y < lo else (hi if y > hi else y)
            z = lo if z < lo else (hi if z > hi else z)
        return (x, y, z)

    def update(self, f_xyz, dt_s):
        """Filter f_xyz over dt_s and return the output codes."""
        self.lowpass_step(f_xyz, dt_s)
        return self.sample()

    def counts_to_mps2(self, counts):
        """Convert output codes back to m/s^2."""
        return tuple(c / self._scale for c in counts)
