"""
The control period: the loop runs at it and the gains are designed for it.

The balance loop, the gain design, the headless runner, the nodes' default rates and
the report all take it from here, so a changed period reaches the design and the loop
together.
"""

CONTROL_PERIOD_S = 5e-3
CONTROL_RATE_HZ = 1.0 / CONTROL_PERIOD_S
