"""
The rate limiter of the references and the output: move toward a target by a bounded step.

One rule for the cmd_vel shaping (body speed and yaw rate), the payload motion limit
(its speed) and the controller's output voltage slew (the MD25 ramp): a value follows
its target but changes by at most `max_step` per call, so a limit of r per second is
`max_step = r * dt_s`.
"""


def slew(value, target, max_step):
    """Return `target`, or `value` moved toward it by `max_step` (>= 0) when it is farther."""
    if target > value + max_step:
        return value + max_step
    if target < value - max_step:
        return value - max_step
    return target
