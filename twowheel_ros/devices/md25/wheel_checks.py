"""
Plausibility checks of the wheels that no single MD25 register shows.

`StuckEncoderCheck`: a wheel driven well above its friction breakaway whose count does
not move while the other wheel's does has a dead encoder channel. `LeadOffCheck`: a
motor that draws 0 A while driven well above breakaway has lost a lead. Both take the
volts the board applied (not the ones asked for) and return the wheels newly found bad.
"""

WHEEL_NAMES = ('left', 'right')


class StuckEncoderCheck:
    """
    Find encoders whose count holds while their motor is driven and the other wheel turns.

    `min_volts`: |applied V| at or above which a free wheel must turn (0 = off);
    `window_s`: how long the count must hold, driven all the time, before it is stuck.
    """

    def __init__(self, min_volts, window_s):
        """Check with `min_volts` (V) held for `window_s` (s)."""
        self.min_volts = float(min_volts)
        self.window_s = float(window_s)
        self.stuck = [False, False]
        self.events = 0
        self.reset()

    def reset(self):
        """Forget the history (after a reconnect or an encoder reset)."""
        self._counts = None
        self._changed_s = [None, None]
        self._driven_s = [None, None]
        self.stuck = [False, False]

    def update(self, now_s, counts, volts):
        """Take one reading; return the indices of wheels found stuck by it."""
        if self._counts is None:
            self._counts = tuple(counts)
            self._changed_s = [now_s, now_s]
        for i in (0, 1):
            if counts[i] != self._counts[i]:
                self._changed_s[i] = now_s
                self.stuck[i] = False
            if self.min_volts > 0.0 and abs(volts[i]) >= self.min_volts:
                if self._driven_s[i] is None:
                    self._driven_s[i] = now_s
            else:
                self._driven_s[i] = None
        self._counts = tuple(counts)
        found = []
        for i in (0, 1):
            other = 1 - i
            if self.stuck[i] or self._driven_s[i] is None:
                continue
            held_s = now_s - max(self._changed_s[i], self._driven_s[i])
            other_moved = now_s - self._changed_s[other] < self.window_s
            if held_s >= self.window_s and other_moved:
                self.stuck[i] = True
                self.events += 1
                found.append(i)
        return found


class LeadOffCheck:
    """
    Find motors that read 0 A for `window_s` while driven all that time.

    `min_volts`: |applied V| at or above which a connected motor draws a current the
    board's 0.1 A steps show (0 = off). A motor is only found after at least two reads.
    """

    def __init__(self, min_volts, window_s):
        """Check with `min_volts` (V) held for `window_s` (s)."""
        self.min_volts = float(min_volts)
        self.window_s = float(window_s)
        self.lead_off = [False, False]
        self.events = 0
        self.reset()

    def reset(self):
        """Forget the history (after a reconnect)."""
        self._zero_since_s = [None, None]
        self.lead_off = [False, False]

    def update(self, now_s, currents_a, volts):
        """Take one current read; return the indices of motors found without a lead."""
        found = []
        for i in (0, 1):
            driven = self.min_volts > 0.0 and abs(volts[i]) >= self.min_volts
            if currents_a[i] != 0.0:
                self.lead_off[i] = False
            if not (driven and currents_a[i] == 0.0):
                self._zero_since_s[i] = None
                continue
            if self._zero_since_s[i] is None:
                self._zero_since_s[i] = now_s
            elif now_s - self._zero_since_s[i] >= self.window_s and not self.lead_off[i]:
                self.lead_off[i] = True
                self.events += 1
                found.append(i)
        return found
