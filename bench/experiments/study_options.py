"""
The command line every control study in bench/experiments/ shares, and what it resolves to.

Each study (`bench_scenarios`, `bench_realism`, `bench_oracle`, `bench_yaw`) builds its
parser with `study_parser`, giving only its own defaults and extra options, and reads
the result with `resolve`: the scenarios, controllers, sensor models and seeds to run,
the vehicle file, the balance loop overrides (`--set`) and LQR design weights
(`--weight`, as `twowheel_gains --weight`) already checked by `BalanceLoop`, and the
path of the JSON the study writes (`--out`, default `bench/results/<study>.json`).
"""

import argparse
import dataclasses
import math
import os

from twowheel_ros.control import gain_design
from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.loop_params import CONTROLLER_NAMES
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.scenarios.catalogue import SCENARIO_NAMES
from twowheel_ros.scenarios.runner import parse_loop_settings

RESULTS_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                           'results')
SENSOR_MODELS = ('realistic', 'ideal')
IO_PATHS = ('rig', 'direct')

# option -> (default, help); a study passes its own defaults by option name.
_COMMON = {
    'scenarios': ('sine', 'comma-separated scenarios (' + ', '.join(SCENARIO_NAMES) + ')'),
    'controllers': ('lqr', 'comma-separated controllers (' + ', '.join(CONTROLLER_NAMES)
                    + ')'),
    'sensors': ('realistic', 'comma-separated sensor models (realistic, ideal)'),
    'seeds': ('0', 'comma-separated simulator seeds'),
    'duration': (None, 'run length, s (default: each scenario in full)'),
    'io': ('rig', 'realistic sensor path: rig (drivers on the emulators) or direct'),
    'jobs': (2, 'parallel processes'),
}


def _names(text):
    return [item.strip() for item in str(text).split(',') if item.strip()]


def study_parser(name, description, **defaults):
    """
    Return the argparse parser of study `name` with the shared options.

    `defaults` overrides the default of a shared option by its name (scenarios,
    controllers, sensors, seeds, duration, io, jobs). The singular spellings
    (--scenario, --controller, --seed) are accepted as well.
    """
    parser = argparse.ArgumentParser(prog=f'bench/experiments/{name}.py',
                                     description=description)
    parser.set_defaults(study=name)

    def default(option):
        return defaults.get(option, _COMMON[option][0])

    def text(option):
        value = default(option)
        return f'{_COMMON[option][1]} (default {value})'

    parser.add_argument('--scenarios', '--scenario', default=default('scenarios'),
                        help=text('scenarios'))
    parser.add_argument('--controllers', '--controller', default=default('controllers'),
                        help=text('controllers'))
    parser.add_argument('--sensors', default=default('sensors'), help=text('sensors'))
    parser.add_argument('--seeds', '--seed', default=default('seeds'), help=text('seeds'))
    parser.add_argument('--duration', type=float, default=default('duration'),
                        help=text('duration'))
    parser.add_argument('--io', choices=IO_PATHS, default=default('io'), help=text('io'))
    parser.add_argument('--jobs', type=int, default=default('jobs'), help=text('jobs'))
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                        help='override a balance loop parameter in every run; repeatable')
    parser.add_argument('--weight', action='append', default=[], metavar='NAME=VALUE',
                        help='design the lqr gains with this LQR weight changed '
                             '(gain_design.DesignWeights, as twowheel_gains --weight); '
                             'repeatable')
    parser.add_argument('--vehicle', default=None,
                        help='vehicle YAML for the simulator, the filter and the gains '
                             '(default: the installed config/vehicle.yaml)')
    parser.add_argument('--out', default=None,
                        help=f'JSON file of the results (default bench/results/{name}.json)')
    return parser


@dataclasses.dataclass(frozen=True)
class Study:
    """What a study's command line resolves to (picklable: worker processes get it)."""

    name: str
    scenarios: tuple
    controllers: tuple
    sensors: tuple
    seeds: tuple
    duration_s: object
    io: str
    jobs: int
    loop_config: dict
    vehicle: object
    out: str
    changes: tuple

    def vehicle_params(self):
        """Return the vehicle parameters of the run (the --vehicle file or the default)."""
        return load_vehicle_params(self.vehicle) if self.vehicle else default_vehicle_params()

    def path(self, sensors):
        """Return the runner's sensor path for a sensor model: 'ideal' or the --io path."""
        return 'ideal' if sensors == 'ideal' else self.io

    def options(self):
        """Return the options as plain JSON values, for the results file."""
        return {'scenarios': list(self.scenarios), 'controllers': list(self.controllers),
                'sensors': list(self.sensors), 'seeds': list(self.seeds),
                'duration_s': self.duration_s, 'io': self.io,
                'changes': list(self.changes)}


def _checked(parser, option, values, allowed, single):
    if not values:
        parser.error(f'--{option}: nothing given')
    for value in values:
        if value not in allowed:
            parser.error(f'--{option}: unknown {value!r}; expected one of '
                         f'{", ".join(allowed)}')
    if single and len(values) != 1:
        parser.error(f'--{option}: this study takes exactly one, got {", ".join(values)}')
    return tuple(values)


def resolve(parser, argv=None, single=()):
    """
    Parse `argv` and return (argparse namespace, Study).

    `single` names the options of which this study takes exactly one value
    ('scenarios', 'controllers', 'sensors'). A bad name, seed, override or weight is
    refused through `parser.error` with the reason.
    """
    args = parser.parse_args(argv)
    scenarios = _checked(parser, 'scenarios', _names(args.scenarios), SCENARIO_NAMES,
                         'scenarios' in single)
    controllers = _checked(parser, 'controllers', _names(args.controllers),
                           CONTROLLER_NAMES, 'controllers' in single)
    sensors = _checked(parser, 'sensors', _names(args.sensors), SENSOR_MODELS,
                       'sensors' in single)
    try:
        seeds = tuple(int(s) for s in _names(args.seeds))
    except ValueError:
        parser.error(f'--seeds: not a list of integers: {args.seeds!r}')
    if not seeds:
        parser.error('--seeds: nothing given')
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        parser.error(f'--duration: must be a positive number of seconds, got {args.duration}')
    try:
        params = (load_vehicle_params(args.vehicle) if args.vehicle
                  else default_vehicle_params())
        loop_config = parse_loop_settings(args.set)
        if args.weight:
            loop_config.update(gain_design.weight_loop_params(params, args.weight))
        BalanceLoop(params, loop_config)
    except (OSError, ValueError) as err:
        parser.error(str(err))
    study = Study(
        name=args.study, scenarios=scenarios, controllers=controllers, sensors=sensors,
        seeds=seeds, duration_s=args.duration, io=args.io, jobs=max(1, args.jobs),
        loop_config=loop_config, vehicle=args.vehicle,
        out=args.out or os.path.join(RESULTS_DIR, f'{args.study}.json'),
        changes=tuple(args.set + args.weight + ([args.vehicle] if args.vehicle else [])))
    return args, study
