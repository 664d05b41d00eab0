"""The paper's claims are answered by the metric that scores what the paper reports."""

from twowheel_ros.scenarios import targets


def test_the_orientation_claims_read_the_heading_settling():
    # The paper's step and staged turn the vehicle on the spot: its orientation is the
    # differential mode, so the common-mode wander that keeps the wheels out of their
    # band must not decide the verdict.
    result = {'fell': False, 'settling_time_s': None, 'settled': False,
              'heading_settling_time_s': 0.52}
    for scenario in ('step', 'staged'):
        claim, value, verdict = targets.paper_claim_verdict(scenario, result)
        assert claim.key == 'heading_settling_time_s' and value == 0.52
        assert verdict == 'as the paper'


def test_a_heading_that_never_settles_or_a_fall_is_not_as_the_paper():
    never = {'fell': False, 'heading_settling_time_s': None}
    assert targets.paper_claim_verdict('step', never)[2] == 'not as the paper (never settled)'
    slow = {'fell': False, 'heading_settling_time_s': 12.0}
    assert targets.paper_claim_verdict('staged', slow)[2] == 'not as the paper'
    fell = {'fell': True, 'heading_settling_time_s': 0.5}
    assert targets.paper_claim_verdict('step', fell)[2] == 'fell'
    assert targets.paper_claim_verdict('sine', {'fell': False})[2] == 'no number to compare'
    assert targets.paper_claim_verdict('push', {'fell': False}) is None
