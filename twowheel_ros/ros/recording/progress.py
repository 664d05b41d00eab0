"""
The live progress display of `twowheel_report`: one line per run.

Each run reports (run name, state, simulated s, scenario length s, real-time factor,
wall s) as it goes. On a terminal the board redraws all its lines in place a few
times a second; otherwise (a log file, CI) it prints a plain line when a run starts,
every `plain_every_s` simulated seconds, and when it ends, so that a log stays short
and readable.
"""

import math
import sys
import time


def progress_line(name, state, sim_s, total_s, rtf, wall_s):
    """Return the text of one run's progress line."""
    parts = [f'{name:<24}', f'{state:<9}']
    if total_s and math.isfinite(sim_s) and sim_s >= 0.0:
        done = min(max(sim_s / total_s, 0.0), 1.0)
        bar = '#' * int(round(20 * done))
        parts.append(f'[{bar:<20}] {sim_s:6.1f} / {total_s:5.1f} s simulated')
    if rtf is not None and math.isfinite(rtf):
        parts.append(f'{rtf:4.2f}x real time')
    if wall_s is not None:
        parts.append(f'{wall_s:5.0f} s wall')
    return '  '.join(parts)


class ProgressBoard:
    """Lines of run progress, redrawn in place on a terminal, plain lines elsewhere."""

    def __init__(self, stream=None, interactive=None, plain_every_s=25.0,
                 redraw_every_s=0.25):
        """Write to `stream` (stdout); `interactive` defaults to stream.isatty()."""
        self._stream = stream or sys.stdout
        if interactive is None:
            interactive = bool(getattr(self._stream, 'isatty', lambda: False)())
        self.interactive = interactive
        self._plain_every_s = plain_every_s
        self._redraw_every_s = redraw_every_s
        self._lines = {}
        self._printed_sim = {}
        self._drawn = 0
        self._last_draw = -math.inf

    def update(self, name, state, sim_s=math.nan, total_s=None, rtf=None, wall_s=None):
        """Record the progress of run `name` and show it."""
        previous = self._lines.get(name)
        self._lines[name] = (state, sim_s, total_s, rtf, wall_s)
        if self.interactive:
            if previous is None or previous[0] != state:
                self._draw()
            elif time.monotonic() - self._last_draw >= self._redraw_every_s:
                self._draw()
            return
        last = self._printed_sim.get(name)
        changed = previous is None or previous[0] != state
        due = (last is not None and math.isfinite(sim_s)
               and sim_s - last >= self._plain_every_s)
        if changed or due:
            self._printed_sim[name] = sim_s if math.isfinite(sim_s) else 0.0
            self._write(progress_line(name, state, sim_s, total_s, rtf, wall_s) + '\n')

    def message(self, text):
        """Print a line of text above the board."""
        if self.interactive:
            self._clear()
            self._write(text + '\n')
            self._drawn = 0
            self._draw()
        else:
            self._write(text + '\n')

    def close(self):
        """Draw the final state (on a terminal) and leave the cursor below it."""
        if self.interactive:
            self._draw()

    def _write(self, text):
        self._stream.write(text)
        self._stream.flush()

    def _clear(self):
        if self._drawn:
            # Cursor up over the board, then clear to the end of the screen.
            self._stream.write(f'\x1b[{self._drawn}F\x1b[J')

    def _draw(self):
        self._clear()
        for name, values in self._lines.items():
            self._stream.write(progress_line(name, *values) + '\n')
        self._drawn = len(self._lines)
        self._last_draw = time.monotonic()
        self._stream.flush()
