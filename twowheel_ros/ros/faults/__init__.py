"""The fault matrix harness: the sim graph stepped in one process, the graph rows."""
