"""Node infrastructure shared by every node: main, executor, QoS, params, messages."""
