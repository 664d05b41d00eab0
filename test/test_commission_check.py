"""check: a good robot passes; each fault gives its own message (against the emulators)."""

import pytest

from twowheel_ros.commission.check import CheckFailed
from twowheel_ros.commission.check import run_check
from twowheel_ros.commission.robot import open_sim_robot
from twowheel_ros.devices.stepper import protocol as proto
from twowheel_ros.model.vehicle import default_vehicle_params

PRIOR = default_vehicle_params()


def _check(rig_settings=None, address=0x58):
    robot = open_sim_robot(PRIOR, rig_settings=rig_settings)
    try:
        return run_check(robot, PRIOR, address)
    finally:
        robot.close()


def test_a_good_robot_passes():
    lines = '\n'.join(_check())
    assert 'MD25 at 0x58, software revision 4' in lines
    assert 'battery 12.0 V' in lines
    assert 'SCA3000 REVID 0x12' in lines
    version = f'stepper protocol {proto.PROTOCOL_MAJOR}.{proto.PROTOCOL_MINOR}'
    assert version in lines and 'home switch closed' in lines


@pytest.mark.parametrize('settings, address, message', [
    ({'md25_address': 0x5A}, 0x58,
     r'MD25 not found at 0x58; an MD25-range address answers: 0x5a\. The board address '
     r'was changed \(pass --md25-address 0x5a'),
    ({'md25_unplugged': True}, 0x58,
     r'MD25 not found at 0x58 \(answering on the bus: nothing\)\. Check the SDA/SCL'),
    ({'md25_revision': 9}, 0x58, r'reports software revision 9, not one of the MD25 '
                                 r'revisions'),
    ({'battery_v': 9.6}, 0x58, r'battery 9\.6 V is low \(below 10\.5 V\): charge it'),
    ({'imu_variant': 'e02'}, 0x58, r'SCA3000-D01 reads 0\.75 g at rest .*the counts fit an '
                                   r'SCA3000-E02 .*set the variant to e02'),
    ({'sca3000_revid': 0x00}, 0x58, r'SCA3000 not found: REVID reads 0x00'),
])
def test_each_fault_has_its_message(settings, address, message):
    with pytest.raises(CheckFailed, match=message):
        _check(settings, address)
