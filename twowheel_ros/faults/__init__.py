"""Fault injection on the simulated rig, the fault matrix rows, verdicts and report."""
