"""The simulator: the plant integrated with sensor models, driving the emulated devices."""
