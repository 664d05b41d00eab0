"""
`--sim-set KEY=VALUE`: how the simulated robot differs from its vehicle file.

Three kinds of key:

- `SECTION.KEY` of the vehicle file (e.g. `motor.resistance=9.2`,
  `imu.offset_x=0.3`, `chassis.com_forward_offset=0.004`): the robot's physics;
- `wiring.FIELD` of `sim.wiring.Wiring` (`swap_channels`, `invert_motor_left`,
  `invert_motor_right`, `invert_encoder_left`, `invert_encoder_right`,
  `accel_axes=-x,-y,z`): how it was built;
- `rig.SETTING` (`md25_address`, `md25_revision`, `sca3000_revid`, `battery_v`,
  `imu_variant`, `md25_unplugged`): the parts fitted.

Values are YAML scalars (`true`, `0x5A`, `9.2`); an unknown key is refused.
"""

import dataclasses

from twowheel_ros.model.vehicle import vehicle_params_from_dict
from twowheel_ros.sim.wiring import Wiring
import yaml

RIG_SETTINGS = ('md25_address', 'md25_revision', 'sca3000_revid', 'battery_v', 'imu_variant',
                'md25_unplugged')


def _value(text):
    text = text.strip()
    if text.lower().startswith('0x'):
        return int(text, 16)
    return yaml.safe_load(text)


def parse_sim_settings(items, sim_vehicle):
    """Return (sim VehicleParams, Wiring, rig settings dict) for the KEY=VALUE items."""
    data = sim_vehicle.to_yaml_dict()
    wiring = {}
    rig = {}
    wiring_fields = {f.name for f in dataclasses.fields(Wiring)}
    vehicle_changed = False
    for item in items:
        if '=' not in item:
            raise ValueError(f'--sim-set needs KEY=VALUE, got {item!r}')
        key, text = item.split('=', 1)
        key = key.strip()
        if '.' not in key:
            raise ValueError(f'--sim-set key {key!r} must be SECTION.KEY, wiring.FIELD or '
                             f'rig.SETTING')
        section, name = key.split('.', 1)
        if section == 'wiring':
            if name not in wiring_fields:
                raise ValueError(f'unknown wiring field {name!r} (known: '
                                 f'{", ".join(sorted(wiring_fields))})')
            wiring[name] = (tuple(a.strip() for a in text.split(',')) if name == 'accel_axes'
                            else _value(text))
        elif section == 'rig':
            if name not in RIG_SETTINGS:
                raise ValueError(f'unknown rig setting {name!r} (known: '
                                 f'{", ".join(RIG_SETTINGS)})')
            rig[name] = _value(text)
        else:
            data.setdefault(section, {})[name] = _value(text)
            vehicle_changed = True
    params = sim_vehicle
    if vehicle_changed:
        params = vehicle_params_from_dict(data, source=f'{sim_vehicle.source} + --sim-set')
    return params, Wiring(**wiring), rig
