"""
What a scored run is judged against: the project's control targets and the paper's claims.

The control targets hold for the realistic sensors and the better controller; every
scenario but `push` (scored by the impulse it survives) keeps the tilt under 3 deg
(2 deg with the payload moving) and the body off the rollers. The paper's claims are
what the source paper reports for its three wheel-trajectory scenarios, restated here
so that the report and the result tables show them beside the measured figure.
`judge` gives the verdict of one metric against one limit.
"""

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class Target:
    """One limit on one metric of metrics.json: met if value < limit (<= if at_most)."""

    key: str
    limit: float
    text: str
    at_most: bool = False


_TILT = Target('max_tilt_deg', 3.0, 'max tilt < 3 deg')
_NO_ROLLER = Target('roller_contact_s', 0.0, 'no roller contact', at_most=True)
_ESTIMATOR = Target('estimator_rms_deg', 0.3, 'estimator RMS < 0.3 deg')

TARGETS = {
    'step': (Target('settling_time_s', 2.0, 'settles < 2 s'),
             Target('overshoot_pct', 5.0, 'overshoot < 5 %'), _TILT, _NO_ROLLER),
    'staged': (Target('overshoot_pct', 5.0, 'overshoot < 5 %'), _TILT, _NO_ROLLER),
    'sine': (Target('tracking_rms_deg', 0.5, 'tracking RMS < 0.5 deg'), _TILT, _ESTIMATOR,
             _NO_ROLLER),
    'payload': (Target('max_tilt_deg', 2.0, 'max tilt < 2 deg'), _NO_ROLLER),
    'combined': (_TILT, _ESTIMATOR, _NO_ROLLER),
    'drive': (_TILT, _NO_ROLLER),
    'sweep': (_TILT, _NO_ROLLER),
}


@dataclasses.dataclass(frozen=True)
class PaperClaim:
    """What the paper reports for a scenario, and the metric that answers it."""

    text: str
    key: str
    measure: str
    limit: object = None


PAPER_CLAIMS = {
    # The wheels turn in opposite directions: the orientation is the differential mode,
    # scored by the heading metrics (the per-wheel ones include the common-mode wander).
    'step': PaperClaim('reaches the target orientation in less than 10 s and keeps the '
                       'body upright', 'heading_settling_time_s',
                       'heading settling time (s)', 10.0),
    'staged': PaperClaim('follows each stage within about 10 s, after a big overshoot in '
                         'the transient', 'heading_settling_time_s',
                         'heading settling time (s)', 10.0),
    'sine': PaperClaim('tracks the sine "efficiently"; the paper gives no number',
                       'tracking_rms_deg', 'tracking RMS (deg)'),
}


def judge(value, limit, at_most=False, settled=None):
    """
    Return the verdict text of one value against its limit.

    'met' or 'MISSED'; a NaN (a fall reset the references) is not a pass; None is
    'MISSED (never settled)' when `settled` is False, else 'not scored'.
    """
    if value is None:
        return 'MISSED (never settled)' if settled is False else 'not scored'
    value = float(value)
    if not math.isfinite(value):
        return 'MISSED'
    return 'met' if (value <= limit if at_most else value < limit) else 'MISSED'


def target_verdicts(scenario, result):
    """Return [(Target, value, verdict)] of a metrics dict against its scenario's targets."""
    return [(target, result.get(target.key),
             judge(result.get(target.key), target.limit, target.at_most,
                   result.get('settled') if target.key == 'settling_time_s' else None))
            for target in TARGETS.get(scenario, ())]


def paper_claim_verdict(scenario, result):
    """Return (PaperClaim, value, verdict) for a scenario the paper ran, else None."""
    claim = PAPER_CLAIMS.get(scenario)
    if claim is None:
        return None
    value = result.get(claim.key)
    if result.get('fell'):
        verdict = 'fell'
    elif claim.limit is None:
        verdict = 'no number to compare'
    else:
        settled = None
        if claim.key == 'settling_time_s':
            settled = result.get('settled')
        elif claim.key == 'heading_settling_time_s':
            # Scored for every step and staged run: null means it never settled.
            settled = value is not None
        verdict = judge(value, claim.limit, settled=settled)
        verdict = {'met': 'as the paper', 'MISSED': 'not as the paper',
                   'MISSED (never settled)': 'not as the paper (never settled)'}.get(
                       verdict, verdict)
    return claim, value, verdict


def paper_claim_rows(runs):
    """
    Return (scenario, claim, measure, controller, value, verdict) rows for the runs.

    `runs` are dicts with 'scenario', 'controller' and 'metrics' (a metrics.json dict);
    runs of scenarios the paper did not run give no row.
    """
    rows = []
    for run in runs:
        found = paper_claim_verdict(run['scenario'], run['metrics'])
        if found is not None:
            claim, value, verdict = found
            rows.append((run['scenario'], claim.text, claim.measure, run['controller'], value,
                         verdict))
    return rows


def target_rows(runs):
    """Return (scenario, controller, target text, value, verdict) rows for the runs."""
    return [(run['scenario'], run['controller'], target.text, value, verdict)
            for run in runs
            for target, value, verdict in target_verdicts(run['scenario'], run['metrics'])]
