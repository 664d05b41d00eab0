"""
Bad-input rows of the fault matrix: malformed and hostile messages on every input topic.

Each row starts the stepped sim graph balancing, then publishes messages a
`hypothesis` strategy generates (derandomised: the same examples every run, no
shrinking) on one topic, a few control samples apart. Required: the robot stays
upright and the controller answers every sample, each kind of message is refused with
a log line naming the topic, and no callback on the topic costs more CPU than a
fraction of the control period (measured with `time.thread_time`, so the machine's
load does not change it).
"""

import math
import subprocess
import sys
import threading
import time

from geometry_msgs.msg import Twist
from geometry_msgs.msg import WrenchStamped
from hypothesis import given
from hypothesis import HealthCheck
from hypothesis import Phase
from hypothesis import settings
from hypothesis import strategies as st
from sensor_msgs.msg import Imu
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory
from trajectory_msgs.msg import JointTrajectoryPoint

from twowheel_ros.control.control_loop import CONTROL_PERIOD_S
from twowheel_ros.faults.verdicts import UPRIGHT_TILT_RAD
from twowheel_ros.ros.faults.process_graph import FAST_DIAG
from twowheel_ros.ros.faults.process_graph import GRAPH_NICENESS
from twowheel_ros.ros.faults.process_graph import ProcessGraph
from twowheel_ros.ros.faults.rig_rows import result
from twowheel_ros.ros.faults.stepped_graph import SteppedGraph
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.qos import qos_for

WHEELS = [conversions.LEFT_WHEEL_JOINT, conversions.RIGHT_WHEEL_JOINT]
# A callback may take at most this share of the control period's CPU.
CALLBACK_BUDGET = 0.5
SETTLE_S = 0.5

bad_floats = st.sampled_from([math.nan, math.inf, -math.inf, 1e30, -1e30, 1e308, -1e12])
any_floats = st.one_of(bad_floats, st.floats(-1.0, 1.0))


def _duration(t_s):
    sec = int(math.floor(t_s))
    return {'sec': sec, 'nanosec': int(round((t_s - sec) * 1e9)) % 1_000_000_000}


def _trajectory(names, points, stamp_s=0.0):
    msg = JointTrajectory()
    msg.joint_names = list(names)
    msg.header.stamp = conversions.stamp_from_ns(max(0, round(stamp_s * 1e9)))
    for t_s, positions in points:
        point = JointTrajectoryPoint(positions=[float(p) for p in positions])
        point.time_from_start.sec = _duration(t_s)['sec']
        point.time_from_start.nanosec = _duration(t_s)['nanosec']
        msg.points.append(point)
    return msg


@st.composite
def bad_trajectories(draw):
    """Draw a wheel_trajectory with one defect: values, names, lengths or time order."""
    defect = draw(st.sampled_from(['value', 'names', 'length', 'backwards', 'empty']))
    n = draw(st.integers(2, 6))
    times = [0.2 * (k + 1) for k in range(n)]
    positions = [[0.1 * k, 0.1 * k] for k in range(n)]
    names = list(WHEELS)
    if defect == 'value':
        k = draw(st.integers(0, n - 1))
        positions[k][draw(st.integers(0, 1))] = draw(bad_floats)
    elif defect == 'names':
        names = draw(st.sampled_from([['left', 'right'], [WHEELS[0]], WHEELS + WHEELS[:1],
                                      [WHEELS[0], WHEELS[0]], []]))
        positions = [p[:len(names)] + [0.0] * max(0, len(names) - 2) for p in positions]
    elif defect == 'length':
        k = draw(st.integers(0, n - 1))
        positions[k] = positions[k][:draw(st.integers(0, 1))] or positions[k] + [0.0]
    elif defect == 'backwards':
        k = draw(st.integers(1, n - 1))
        times[k] = times[k - 1] - draw(st.floats(0.01, 0.5))
    else:
        return _trajectory(names, [])
    return _trajectory(names, list(zip(times, positions)))


@st.composite
def absurd_trajectories(draw):
    """Draw a well-formed wheel_trajectory with finite but absurd positions or times."""
    size = draw(st.sampled_from([1e6, 1e12, 1e30, -1e30]))
    late = draw(st.sampled_from([0.0, 1e6]))
    return _trajectory(WHEELS, [(0.5 + late, [size, size]), (1.0 + late, [size, -size])])


@st.composite
def competing_trajectories(draw):
    """Draw a valid, short wheel_trajectory near the start pose (one of two publishers')."""
    n = draw(st.integers(2, 5))
    small = st.floats(-0.5, 0.5)
    return _trajectory(WHEELS, [(0.2 * (k + 1), (draw(small), draw(small))) for k in range(n)])


def long_trajectory(points=100_000):
    """Return a valid wheel_trajectory of `points` points at 1 ms (a standstill)."""
    return _trajectory(WHEELS, [(0.001 * (k + 1), (0.0, 0.0)) for k in range(points)])


@st.composite
def bad_twists(draw):
    """Draw a cmd_vel Twist with a non-finite or absurd speed or turn rate."""
    msg = Twist()
    msg.linear.x = draw(any_floats)
    msg.angular.z = draw(bad_floats)
    if draw(st.booleans()):
        msg.linear.x, msg.angular.z = msg.angular.z, msg.linear.x
    return msg


@st.composite
def bad_setpoints(draw):
    """Draw a payload/setpoint outside the stroke or not finite."""
    return Float64(data=draw(st.one_of(bad_floats, st.sampled_from([-0.01, 0.049, 1.0]))))


@st.composite
def bad_joint_states(draw, now_s):
    """Draw a joint_states with NaN, wrong names or lengths, or a stamp in the past."""
    defect = draw(st.sampled_from(['value', 'names', 'length', 'backwards']))
    msg = JointState()
    msg.name = list(WHEELS)
    msg.position = [0.0, 0.0]
    msg.velocity = [0.0, 0.0]
    stamp_s = now_s()
    if defect == 'value':
        msg.position = [draw(bad_floats), 0.0]
    elif defect == 'names':
        msg.name = draw(st.sampled_from([['a', 'b'], [WHEELS[0], WHEELS[0]]]))
    elif defect == 'length':
        msg.position = [0.0]
    else:
        stamp_s -= draw(st.floats(0.05, 10.0))
    msg.header.stamp = conversions.stamp_from_ns(max(0, round(stamp_s * 1e9)))
    return msg


@st.composite
def bad_imus(draw, now_s):
    """Draw an imu/data with a NaN or non-unit orientation, bad covariance or an old stamp."""
    defect = draw(st.sampled_from(['quaternion', 'zero', 'covariance', 'backwards']))
    msg = Imu()
    msg.orientation.w = 1.0
    stamp_s = now_s()
    if defect == 'quaternion':
        msg.orientation.y = draw(bad_floats)
    elif defect == 'zero':
        msg.orientation.w = 0.0
    elif defect == 'covariance':
        msg.orientation_covariance[4] = draw(bad_floats)
    else:
        stamp_s -= draw(st.floats(0.05, 10.0))
    msg.header.stamp = conversions.stamp_from_ns(max(0, round(stamp_s * 1e9)))
    return msg


@st.composite
def bad_wheel_cmds(draw):
    """Draw a wheel_cmd with non-finite or absurd volts or the wrong length."""
    length = draw(st.sampled_from([0, 1, 2, 3]))
    data = [draw(bad_floats) if length == 2 else 0.0 for _ in range(length)]
    return Float64MultiArray(data=data)


@st.composite
def bad_wrenches(draw):
    """Draw a sim/disturbance with a non-finite force or height."""
    msg = WrenchStamped()
    msg.wrench.force.x = draw(st.sampled_from([math.nan, math.inf, 1.0]))
    if msg.wrench.force.x == 1.0:
        msg.header.frame_id = conversions.BASE_FRAME
        msg.wrench.torque.y = draw(st.sampled_from([math.nan, math.inf]))
    return msg


class CallbackCost:
    """Wraps the subscription callbacks of `topic` in `nodes` to time their CPU."""

    def __init__(self, nodes, topic):
        """Wrap every subscription whose topic ends in `topic`."""
        self.worst_s = 0.0
        self.calls = 0
        self.wrapped = 0
        for node in nodes:
            for sub in node.subscriptions:
                if sub.topic_name.rstrip('/').endswith('/' + topic.lstrip('/')):
                    sub.callback = self._timed(sub.callback)
                    self.wrapped += 1

    def _timed(self, callback):
        def timed(*args):
            cpu0 = time.thread_time()
            try:
                return callback(*args)
            finally:
                self.calls += 1
                self.worst_s = max(self.worst_s, time.thread_time() - cpu0)
        return timed


def _logs_naming(trace, since_s, words):
    return [e for e in trace.logs if e.t_s >= since_s - 1e-9 and e.level >= 30
            and any(word in e.text for word in words)]


def run_bad_input_row(fault, expected, topic, msg_type, messages, words, counter,
                      samples_between=2, examples=12, need_log=True, publishers=1):
    """
    Run one bad-input row; `messages(graph)` returns a hypothesis strategy or a list.

    `words`: what a refusal log line must contain (one of them); `counter`: the
    diagnostics value that must count the refusals. With `publishers` > 1 the messages
    go out from that many publishers in turn.
    """
    with SteppedGraph() as graph:
        pubs = [graph.publisher(msg_type, topic)]
        for _ in range(publishers - 1):
            pubs.append(graph.probe.create_publisher(msg_type, topic, qos_for(topic)))
        graph.wait_matched()
        cost = CallbackCost([graph.sim, graph.controller], topic)
        graph.run(SETTLE_S)
        onset = graph.t_s
        steps0 = graph.controller.steps
        samples0 = len(graph.trace.samples)
        sent = []

        def send(msg):
            pubs[len(sent) % len(pubs)].publish(msg)
            sent.append(msg)
            for _ in range(samples_between):
                graph.step()
            if not graph.trace.upright(onset):
                raise AssertionError('the robot fell')

        source = messages(graph)
        failure = None
        try:
            if isinstance(source, list):
                for msg in source:
                    send(msg)
            else:
                settings(max_examples=examples, derandomize=True, database=None,
                         phases=[Phase.generate], deadline=None,
                         suppress_health_check=list(HealthCheck))(given(source)(send))()
        except AssertionError as exc:
            failure = f'{exc} after {len(sent)} messages, the last: {_short(sent[-1])}'
        except Exception as exc:  # noqa: B902 - a callback that raises is the finding
            failure = (f'a callback raised {type(exc).__name__}: {exc} (the node would '
                       f'crash) on message {len(sent)}: {_short(sent[-1])}')
        graph.run(0.5)
        trace = graph.trace
        answered = graph.controller.steps - steps0
        samples = len(trace.samples) - samples0
        logs = _logs_naming(trace, onset, words)
        period_s = graph.sim.period_s
        upright = trace.upright(onset)
    counted = _counted(trace, onset, counter)
    budget_ok = cost.worst_s <= CALLBACK_BUDGET * period_s
    observed = (f'{len(sent)} messages: {"upright" if upright else "FELL"} (worst tilt '
                f'{math.degrees(trace.worst_tilt_rad(onset)):.2f} deg), {answered} of '
                f'{samples} samples answered, {len(logs)} refusal log lines'
                f'{f" (first: {logs[0].text})" if logs else ""}, {counter} on diagnostics: '
                f'{counted:g}, worst callback CPU '
                f'{cost.worst_s * 1e3:.2f} ms (budget {CALLBACK_BUDGET * period_s * 1e3:.1f})')
    if failure:
        observed = f'{failure}; {observed}'
    passed = (failure is None and upright and answered >= samples and budget_ok
              and (logs or not need_log) and counted > 0)
    detect = None if not logs else logs[0].t_s - onset
    return result('bad input', fault, expected, passed, observed, detect, None)


def _counted(trace, since_s, counter):
    """Return the largest value of a diagnostics key holding `counter` from `since_s` on."""
    values = [0.0]
    for event in trace.diagnostics:
        if event.t_s >= since_s - 1e-9:
            for key, value in (event.values or {}).items():
                if counter in key:
                    try:
                        values.append(float(value))
                    except ValueError:
                        continue
    return max(values)


def _short(msg, limit=160):
    text = repr(msg)
    return text if len(text) <= limit else text[:limit] + '...'


FLOOD_HZ = 10_000.0
FLOOD_S = 2.0
# Held by the controller through the flood: this share of its nominal step rate.
FLOOD_RATE_SHARE = 0.9


def _lines(stream, into):
    for line in stream:
        into.append((time.monotonic(), line.strip()))


def cmd_vel_flood():
    """
    Flood cmd_vel at 10 kHz for 2 s from a process of its own at the real-time sim graph.

    The graph runs above the load's priority, as the CPU rows show a robot's control
    processes must: what is measured is the flood's cost inside the graph.
    """
    fault = (f'cmd_vel flood: zero Twists at {FLOOD_HZ:.0f} msg/s for {FLOOD_S:g} s from '
             f'another process, sim graph in real time at niceness {GRAPH_NICENESS}')
    expected = (f'upright, the controller at {FLOOD_RATE_SHARE:.0%} of its step rate or more, '
                'the excess dropped unread, counted on diagnostics and logged')
    overrides = {'sim': FAST_DIAG, 'balance_controller': FAST_DIAG}
    with ProcessGraph('sim', overrides) as graph:
        failure = graph.balancing() or graph.renice(GRAPH_NICENESS)
        if failure:
            return result('bad input', fault, expected, False, failure, None, None)
        probe = graph.probe
        lines = []
        flood = subprocess.Popen(
            [sys.executable, '-m', 'twowheel_ros.ros.faults.flood', '--namespace',
             graph.namespace, '--rate', str(FLOOD_HZ), '--duration', str(FLOOD_S)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        reader = threading.Thread(target=_lines, args=(flood.stdout, lines), daemon=True)
        reader.start()
        cpu = []
        try:
            graph.spin_until(lambda: lines, 60.0)
            cpu.append((time.monotonic(), graph.cpu_s('balance_controller')))
            graph.spin_until(lambda: flood.poll() is not None, 60.0)
            cpu.append((time.monotonic(), graph.cpu_s('balance_controller')))
            graph.spin_for(1.0)
            cpu.append((time.monotonic(), graph.cpu_s('balance_controller')))
        finally:
            if flood.poll() is None:
                flood.kill()
            flood.wait()
            reader.join(timeout=5.0)
    starts = [t for t, line in lines if line == 'flooding']
    report = next((line for _, line in lines if line.startswith('sent')), 'no report')
    if not starts:
        return result('bad input', fault, expected, False,
                      f'the flood did not start: {lines[-3:]}', None, None)
    t0 = starts[0] - probe.t0
    t1 = t0 + FLOOD_S
    steps = sum(1 for t, _ in probe.states if t0 <= t <= t1)
    rate_hz = steps / FLOOD_S
    nominal_hz = 1.0 / CONTROL_PERIOD_S
    worst = probe.worst_tilt_rad(t0)
    inputs = probe.statuses('balance_controller: inputs', t0)
    dropped = inputs[-1].values.get('cmd_vel dropped (rate limit)', '?') if inputs else '?'
    accepted = inputs[-1].values.get('cmd_vel accepted', '?') if inputs else '?'
    logs = [e for e in probe.logs if e.t_s >= t0 and 'cmd_vel' in e.text and e.level >= 30]
    upright = not probe.on_roller and worst < UPRIGHT_TILT_RAD
    counted = dropped not in ('?', '0')
    passed = upright and rate_hz >= FLOOD_RATE_SHARE * nominal_hz and counted and logs
    share = [(cpu_b - cpu_a) / (wall_b - wall_a)
             for (wall_a, cpu_a), (wall_b, cpu_b) in zip(cpu, cpu[1:])]
    observed = (f'flood {report}: controller {rate_hz:.0f} steps/s of {nominal_hz:.0f}, '
                f'its process at {share[0]:.0%} of a core during the flood and '
                f'{share[1]:.0%} in the second after, '
                f'{"upright" if upright else "FELL"} (worst tilt {math.degrees(worst):.2f} '
                f'deg); on diagnostics cmd_vel accepted {accepted}, dropped {dropped}; '
                f'{len(logs)} log lines{f" (first: {logs[0].text})" if logs else ""}')
    detect = None if not logs else logs[0].t_s - t0
    return result('bad input', fault, expected, passed, observed, detect, None)


REFUSED = ('refused with a log line naming the topic and counted on diagnostics, the robot '
           'keeps balancing, every sample answered, no callback over half the control period')


def bad_input_rows():
    """Return the bad-input rows as (fault, runner) pairs, runner() -> result dict."""
    def row(fault, topic, msg_type, messages, words, counter, **kwargs):
        expected = kwargs.pop('expected', REFUSED)
        return fault, lambda: run_bad_input_row(fault, expected, topic, msg_type, messages,
                                                words, counter, **kwargs)

    def now(graph):
        return graph.sim.sim_time_s

    return (
        row('wheel_trajectory: NaN/inf/huge values, wrong joint names and lengths, time '
            'going backwards, no points (hypothesis)', 'wheel_trajectory', JointTrajectory,
            lambda g: bad_trajectories(), ('wheel_trajectory',),
            'wheel_trajectory refused'),
        row('wheel_trajectory: finite but absurd positions (1e6..1e30 rad) or times '
            '(hypothesis)', 'wheel_trajectory', JointTrajectory,
            lambda g: absurd_trajectories(), ('wheel_trajectory', 'trajectory'),
            'wheel_trajectory refused', samples_between=40, examples=6),
        row('wheel_trajectory: 100 000 points', 'wheel_trajectory', JointTrajectory,
            lambda g: [long_trajectory()], ('wheel_trajectory', 'trajectory'),
            'wheel_trajectory refused', samples_between=100, need_log=False,
            expected='bounded or refused; the robot keeps balancing, every sample answered, '
                     'no callback over half the control period'),
        row('cmd_vel: NaN/inf/huge speeds (hypothesis)', 'cmd_vel', Twist,
            lambda g: bad_twists(), ('cmd_vel',), 'cmd_vel refused'),
        row('payload/setpoint: NaN/inf, outside the stroke (hypothesis)', 'payload/setpoint',
            Float64, lambda g: bad_setpoints(), ('payload/setpoint',), 'payload/setpoint refused'),
        row('joint_states from a second publisher: NaN, wrong names and lengths, stamps '
            'going backwards (hypothesis)', 'joint_states', JointState,
            lambda g: bad_joint_states(now(g)), ('joint_states',), 'joint_states refused'),
        row('imu/data from a second publisher: NaN or zero quaternion, bad covariance, '
            'stamps going backwards (hypothesis)', 'imu/data', Imu,
            lambda g: bad_imus(now(g)), ('imu/data',), 'imu/data refused'),
        row('wheel_cmd from a second publisher: NaN/inf/huge volts, wrong lengths '
            '(hypothesis)', 'wheel_cmd', Float64MultiArray, lambda g: bad_wheel_cmds(),
            ('wheel_cmd',), 'rejected_commands'),
        row('payload/target from a second publisher: NaN/inf/huge (hypothesis)',
            'payload/target', Float64, lambda g: bad_setpoints(), ('payload/target',),
            'rejected_targets'),
        row('sim/disturbance: non-finite force or height (hypothesis)', 'sim/disturbance',
            WrenchStamped, lambda g: bad_wrenches(), ('sim/disturbance',), 'refused_disturbances',
            examples=6),
        row('wheel_trajectory from two publishers in turn, 40 messages/s (hypothesis)',
            'wheel_trajectory', JointTrajectory, lambda g: competing_trajectories(),
            ('wheel_trajectory',), 'wheel_trajectory dropped (rate limit)', samples_between=5,
            examples=40, publishers=2,
            expected='the newest in force, the excess over wheel_trajectory_max_rate_hz '
                     'dropped unread and logged; the robot keeps balancing, every sample '
                     'answered, no callback over half the control period'),
        ('cmd_vel: 10 kHz flood', cmd_vel_flood),
    )
