"""
The QoS profiles of the twowheel_ros graph, one per kind of topic.

doc/interfaces.md: sensor streams use the sensor-data profile (best effort, keep last
5); commands, references and state use reliable, keep last 10. A best-effort
subscriber accepts both kinds of publisher, a reliable one only reliable
publishers, so `TOPIC_QOS` names the profile for each topic and every node
(publisher and subscriber) takes it from there.
"""

from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy

SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

RELIABLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

# Streams scored from a recorder (sim/state, sim/totals, balance_controller/state): a
# reliable writer keeps only its history for a reader that lags, and a recorder in
# another process lags the lockstep graph at times (make demo lost samples of sim/state
# at depth 10, and at depth 1000 while other benchmarks loaded the machine), so these
# keep 5000 samples (25 s of simulated time).
RECORDED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5000,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

# rclpy's TimeSource subscribes to /clock best effort, depth 1: publishing reliable is
# compatible with it and with best-effort tools.
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

TOPIC_QOS = {
    # sensor streams
    'imu/data_raw': SENSOR_QOS,
    'imu/data': SENSOR_QOS,
    'md25/encoder_ticks': SENSOR_QOS,
    # state (joint_states feeds the controller and robot_state_publisher, which
    # subscribes reliable: publishing best effort would feed nothing there)
    'joint_states': RELIABLE_QOS,
    'odom': RELIABLE_QOS,
    'diagnostics': RELIABLE_QOS,
    'sim/ground_truth': RELIABLE_QOS,
    'sim/state': RECORDED_QOS,
    'sim/totals': RECORDED_QOS,
    'balance_controller/state': RECORDED_QOS,
    # commands and references
    'wheel_cmd': RELIABLE_QOS,
    'payload/target': RELIABLE_QOS,
    'payload/setpoint': RELIABLE_QOS,
    'wheel_trajectory': RELIABLE_QOS,
    'cmd_vel': RELIABLE_QOS,
    'sim/disturbance': RELIABLE_QOS,
    'clock': CLOCK_QOS,
}


def qos_for(topic):
    """
    Return the QoS profile of a graph topic (relative name as in doc/interfaces.md).

    Raises ValueError for a topic the graph does not define, so that a typo does
    not silently pick a default profile.
    """
    try:
        return TOPIC_QOS[topic]
    except KeyError:
        raise ValueError(
            f'topic {topic!r} has no QoS in twowheel_ros.ros.infra.qos.TOPIC_QOS') from None
