"""
The connect / fault / reconnect bookkeeping shared by the three device I/O classes.

`Md25Io`, `ImuIo` and `ActuatorIo` (used by the hardware nodes and by the sim) keep a
device handle, count failed operations, escalate `error_limit` failures in a row to a
fault (the device's safe state, diagnostics ERROR) and try to reconnect every
`reconnect_period` seconds, never crash-looping. This class holds that state machine
once; each I/O class names its device, the errors its `connect()` may raise, and what
it does on connecting and on entering a fault.
"""

from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.graph_node import heard


class DeviceLink:
    """
    Connection state of one device: handle, error counters, fault and reconnect time.

    Subclasses set DEVICE (the name in log lines), CONNECT_ERRORS (the exceptions a
    failed `connect()` raises), CONNECT_VERB and FAULT_ACTION (log wording), and
    override `_attach(device)` (store the new handle) and, if needed,
    `_before_connect()` and `_on_fault()`; `diagnostic(now_s)` builds the status that
    `maybe_publish_diagnostics` sends on the `_diag_pub` publisher.
    """

    DEVICE = 'device'
    CONNECT_ERRORS = (OSError, ValueError)
    CONNECT_VERB = 'connect'
    FAULT_ACTION = ''

    def _init_link(self, node, connect, settings, hardware_id):
        """Set up the bookkeeping; `connect()` opens the device or raises."""
        self._node = node
        self._log = node.get_logger()
        self._connect = connect
        self.settings = dict(settings)
        self.hardware_id = hardware_id
        self.faulted = False
        self.fault_reason = ''
        self.consecutive_errors = 0
        self.total_errors = 0
        self.reconnects = 0
        self.last_error = ''
        self._next_reconnect_s = None
        self._next_diag_s = None
        self._diag_now = False

    def _before_connect(self):
        """Release a previous handle before a new connection (default: nothing)."""

    def _attach(self, device):
        raise NotImplementedError

    def _on_fault(self):
        """Put the device in its safe state on entering a fault (default: nothing)."""

    def _try_connect(self, now_s, first=False, **connect_kwargs):
        """Open the device (`connect(**connect_kwargs)`); on failure enter or stay in the fault."""
        self._next_reconnect_s = now_s + self.settings['reconnect_period']
        self._before_connect()
        try:
            device = self._connect(**connect_kwargs)
        except self.CONNECT_ERRORS as exc:
            self.last_error = str(exc)
            if first or not self.faulted:
                self._enter_fault(f'cannot {self.CONNECT_VERB}: {exc}')
            else:
                self._log.warning(f'{self.DEVICE} reconnect failed: {exc}',
                                  throttle_duration_sec=10.0)
            return False
        if not first:
            self.reconnects += 1
            self._log.info(f'{self.DEVICE} back ({self.hardware_id})')
        self.faulted = False
        self.fault_reason = ''
        self.consecutive_errors = 0
        self._diag_now = True
        self._attach(device)
        return True

    def _enter_fault(self, reason, retry=True):
        self.faulted = True
        self.fault_reason = reason
        self._diag_now = True
        then = self._retry_plan() if retry else 'no reconnect'
        self._log.error(f'{self.DEVICE} fault: {reason}; {self.FAULT_ACTION}{then}')
        self._on_fault()

    def _retry_plan(self):
        """Return how a fault is retried, for the log line that reports it."""
        return f'retrying every {self.settings["reconnect_period"]:.2f} s'

    def _on_diagnostics_due(self, now_s):
        """Refresh slow readings before a periodic diagnostic (default: nothing)."""

    def diagnostic(self, now_s):
        """Return the DiagnosticStatus of the device now."""
        raise NotImplementedError

    def maybe_publish_diagnostics(self, stamp, now_s):
        """Publish the diagnostics when due (`diagnostics_period`) or after a change."""
        due = self._next_diag_s is None or now_s >= self._next_diag_s
        if not (due or self._diag_now):
            return
        if due:
            self._next_diag_s = now_s + self.settings['diagnostics_period']
            self._on_diagnostics_due(now_s)
        self._diag_now = False
        if heard(self._diag_pub):
            self._diag_pub.publish(conversions.diagnostic_array(stamp, [self.diagnostic(now_s)]))

    def set_setting(self, name, value):
        """Apply a run-time parameter change (already validated)."""
        if name in self.settings:
            self.settings[name] = value

    def link_diagnostics(self):
        """Return the error and reconnect counters as diagnostic key-values."""
        return {
            'errors_total': self.total_errors,
            'errors_in_a_row': self.consecutive_errors,
            'reconnects': self.reconnects,
            'last_error': self.last_error,
        }

    def _count_error(self, exc, what='operations'):
        """Count one failed operation; `error_limit` in a row enter the fault."""
        self.total_errors += 1
        self.consecutive_errors += 1
        self.last_error = str(exc)
        self._log.warning(f'{self.DEVICE} error ({self.consecutive_errors} in a row): {exc}',
                          throttle_duration_sec=1.0)
        if self.consecutive_errors >= self.settings['error_limit'] and not self.faulted:
            self._enter_fault(f'{self.consecutive_errors} failed {what} in a row, last: {exc}')
