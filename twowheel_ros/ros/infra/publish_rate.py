"""
Publish rates decoupled from the sample rate: which samples of a stream go out.

A node samples at its own `rate` and publishes each stream at the rate its
consumers need (a parameter of the stream, in Hz). `PublishSchedule` counts the
messages the stream owes (the time since the last sample times its rate) and lets
a sample out when it owes at least half a message: the nearest sample to each of
the stream's instants, so that a 50 Hz stream from 200 Hz samples goes out every
fourth sample even when the samples jitter, and a stream at the sample rate (or
above) goes out on every sample. What is owed never exceeds one message, so a
pause is not followed by a burst. The rate is read on every call: a parameter
change applies at once.
"""

from twowheel_ros.ros.infra.params_decl import ParamSpec


def publish_rate_spec(name, default_hz, topic, high_hz=2000.0):
    """Return the ParamSpec of a stream's publish rate (Hz)."""
    return ParamSpec(name, float(default_hz),
                     f'publish rate of {topic} (at most one message per sample)', 'Hz',
                     0.1, high_hz)


class PublishSchedule:
    """Decide, sample by sample, whether a stream is due at its publish rate."""

    def __init__(self):
        """Start with nothing sent: the first sample is due."""
        self._owed = None
        self._last_s = None

    def due(self, now_s, rate_hz):
        """Return True if the sample at `now_s` (s) goes out at `rate_hz`."""
        if self._owed is None:
            # The first message: the next is owed one interval from now.
            self._owed = -0.5
            self._last_s = now_s
            return True
        self._owed += max(0.0, now_s - self._last_s) * rate_hz
        self._last_s = now_s
        # A millionth of a message of slack: sample times are sums of float periods.
        if self._owed < 0.5 - 1e-6:
            return False
        self._owed = min(self._owed - 1.0, 0.0)
        return True
