"""Recording runs from the graph (run recorder, MCAP bags) and the demo report."""
