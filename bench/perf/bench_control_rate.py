"""
Benchmark: the control rate chosen by design, from closed-loop figures at each rate.

    .venv/bin/python bench/perf/bench_control_rate.py [--rates 80,100,200]
        [--scenarios step,staged,sine,payload,drive,combined] [--seeds 0,1]
        [--duration S] [--jobs N] [--true-tilt] [--json PATH] [--set NAME=VALUE ...]

For each rate and seed the headless runner (`scenarios.runner.run_scenario`, lqr,
gains designed by the loop for that period) runs every scenario twice: on the
realistic rig (the drivers on the emulators, sensor noise, the MD25 output stage)
and on ideal sensors, the floor of what any estimator could give the same law at
that rate. A rate meets the targets when no realistic run falls and each of its
figures, the mean over the seeds, is within 10 % of the best rate's (plus a small
absolute slack per figure, so that a figure near zero is not judged on its noise);
the default is the lowest such rate. It also prints the design's worst closed-loop
spectral radius at each rate (`gain_design.worst_radius`: the MD25's ticks and the
delay margin, below 1 is stable with margin).

A period that is not a whole number of the simulator's 1 ms physics steps (80 Hz)
runs on the largest physics step below 1 ms that divides it.

`--true-tilt` adds a run per scenario and rate: the rig with the loop handed the
simulator's true tilt and tilt rate instead of its estimate (a diagnosis that
separates the estimator from the law; never a score). `--exact-volts` adds one with
the tilt filter handed the mean volts the MD25 really applied over each period (a
diagnosis that separates the filter's input model from the rest of the filter).

Writes bench/results/control_rate.json (or --json).
"""

import argparse
import dataclasses
import json
import math
import multiprocessing
import os

from twowheel_ros.control import gain_design
from twowheel_ros.model.plant import PHYSICS_DT_S
from twowheel_ros.model.plant import PlantConfig
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios import provenance
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import parse_loop_settings
from twowheel_ros.scenarios.runner import RigIo
from twowheel_ros.scenarios.runner import run_scenario
from twowheel_ros.scenarios.runner import SimulatorIo

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
DEFAULT_JSON = os.path.join(ROOT, 'bench', 'results', 'control_rate.json')
SCENARIOS = ('step', 'staged', 'sine', 'payload', 'drive', 'combined')
# Figure: absolute slack beside the 10 % (lower is better for every one).
FIGURES = {
    'max_tilt_deg': 0.05,
    'rms_tilt_deg': 0.05,
    'tracking_rms_deg': 0.05,
    'estimator_rms_deg': 0.02,
    'settling_time_s': 0.05,
    'overshoot_pct': 0.5,
    'payload_max_error_mm': 0.1,
}
RELATIVE_TOLERANCE = 0.10


def physics_dt_s(period_s):
    """Return the largest physics step (s) up to PHYSICS_DT_S that divides the period."""
    return period_s / math.ceil(period_s / PHYSICS_DT_S - 1e-9)


class ExactVoltsRig(RigIo):
    """The rig, whose measurements carry the mean volts the MD25 applied over the period."""

    def __init__(self, params, seed, plant=None):
        """Build the rig as RigIo does."""
        super().__init__(params, seed, plant=plant)
        self._mean_v = None

    def advance(self, duration_s):
        """Advance one control period, a physics step at a time, summing the volts."""
        rig = self.rig
        steps = round(duration_s / rig.dt_s)
        sums = [0.0, 0.0]
        for _ in range(steps):
            rig.step()
            volts = rig.simulator.applied_volts
            sums[0] += volts[0]
            sums[1] += volts[1]
        self._mean_v = (sums[0] / steps, sums[1] / steps)

    def read(self, t_s):
        """Return the measurement of t_k with the volts of the period before it."""
        meas = super().read(t_s)
        if self._mean_v is None:
            return meas
        return dataclasses.replace(meas, applied_volts=self._mean_v)


def _run_one(job):
    name, rate_hz, io, seed, duration_s, loop_config = job
    params = default_vehicle_params()
    scenario = build_scenario(name, params, duration_s=duration_s)
    true_tilt = io == 'true_tilt'
    period_s = 1.0 / rate_hz
    dt_s = physics_dt_s(period_s)
    plant = PlantConfig(dt_s=dt_s) if abs(dt_s - PHYSICS_DT_S) > 1e-12 else None
    plant_io = None
    if io == 'exact_volts':
        plant_io = ExactVoltsRig(params, seed, plant=plant)
    elif plant is not None:
        plant_io = (SimulatorIo(params, seed, ideal=True, plant=plant) if io == 'ideal'
                    else RigIo(params, seed, plant=plant))
    result = run_scenario(scenario, params, 'lqr', 'ideal' if io == 'ideal' else 'rig', seed,
                          loop_config=loop_config, period_s=period_s,
                          true_tilt=true_tilt, plant_io=plant_io)
    metrics = {key: result.metrics.get(key) for key in FIGURES}
    metrics['fell'] = bool(result.metrics.get('fell'))
    return job, metrics


def seed_mean(per_seed):
    """Return one run's figures from the runs of several seeds: means, fell if any fell."""
    out = {}
    for key in FIGURES:
        values = [m[key] for m in per_seed if _finite(m[key])]
        out[key] = sum(values) / len(values) if len(values) == len(per_seed) else None
    out['fell'] = any(m['fell'] for m in per_seed)
    return out


def _radius(rate_hz):
    params = default_vehicle_params()
    period_s = 1.0 / rate_hz
    try:
        schedule = gain_design.design_schedule(params, period_s=period_s)
        radius, mode, what, _, _ = gain_design.worst_radius(params, schedule,
                                                            period_s=period_s)
    except ValueError as err:
        return {'radius': None, 'why': str(err)}
    return {'radius': radius, 'mode': mode, 'case': str(what)}


def _finite(value):
    return value is not None and isinstance(value, (int, float)) and math.isfinite(value)


def judge(realistic, rates):
    """Return {rate: (meets, [reasons])} of the 10 % rule over the realistic runs."""
    verdicts = {}
    for rate in rates:
        reasons = []
        for name, runs in realistic.items():
            mine = runs[rate]
            if mine['fell']:
                reasons.append(f'{name}: fell')
                continue
            for key, slack in FIGURES.items():
                values = [runs[r][key] for r in rates if not runs[r]['fell']
                          and _finite(runs[r][key])]
                if not values:
                    continue
                if not _finite(mine[key]):
                    reasons.append(f'{name} {key}: none at this rate')
                    continue
                best = min(values)
                if mine[key] > best * (1.0 + RELATIVE_TOLERANCE) + slack:
                    reasons.append(f'{name} {key} {mine[key]:.3g} vs best {best:.3g}')
        verdicts[rate] = (not reasons, reasons)
    return verdicts


def main(argv=None):
    """Run every scenario at every rate, print the figures and the chosen rate."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rates', default='80,100,200', help='Hz, comma-separated')
    parser.add_argument('--scenarios', default=','.join(SCENARIOS))
    parser.add_argument('--seeds', default='0,1', help='comma-separated (default 0,1)')
    parser.add_argument('--duration', type=float, default=None,
                        help='s per run (default: each scenario its own)')
    parser.add_argument('--jobs', type=int, default=1, help='parallel runs (default 1)')
    parser.add_argument('--true-tilt', action='store_true',
                        help='also run the rig with the true tilt (diagnosis)')
    parser.add_argument('--exact-volts', action='store_true',
                        help='also run the rig with the volts really applied (diagnosis)')
    parser.add_argument('--json', default=DEFAULT_JSON)
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                        help='override a balance loop parameter in every run; repeatable')
    args = parser.parse_args(argv)
    try:
        loop_config = parse_loop_settings(args.set)
    except ValueError as err:
        parser.error(str(err))
    rates = sorted(float(r) for r in args.rates.split(','))
    names = [n for n in args.scenarios.split(',') if n]
    paths = (('rig', 'ideal') + (('true_tilt',) if args.true_tilt else ())
             + (('exact_volts',) if args.exact_volts else ()))
    seeds = [int(s) for s in args.seeds.split(',') if s]
    jobs = [(name, rate, io, seed, args.duration, loop_config) for name in names
            for rate in rates for io in paths for seed in seeds]
    if args.jobs > 1:
        with multiprocessing.Pool(args.jobs) as pool:
            done = pool.map(_run_one, jobs)
    else:
        done = [_run_one(job) for job in jobs]
    per_seed = {io: {} for io in paths}
    for (name, rate, io, seed, _, _), metrics in done:
        per_seed[io].setdefault(name, {}).setdefault(rate, {})[seed] = metrics
    runs = {io: {name: {rate: seed_mean(list(by_seed.values()))
                        for rate, by_seed in per.items()}
                 for name, per in by.items()} for io, by in per_seed.items()}
    verdicts = judge(runs['rig'], rates)
    radii = {rate: _radius(rate) for rate in rates}
    keys = list(FIGURES) + ['fell']
    diagnoses = [io for io in ('true_tilt', 'exact_volts') if io in runs]
    extra = ''.join(f' | {io.replace("_", " ")}: fell, max_tilt_deg, rms_tilt_deg'
                    for io in diagnoses)
    print('| scenario | rate Hz | ' + ' | '.join(keys) + ' | floor (ideal) tracking_rms_deg'
          + extra + ' |')
    print('|---|---|' + '---|' * (len(keys) + 1 + len(diagnoses)))
    for name in names:
        for rate in rates:
            m = runs['rig'][name][rate]
            cells = [('-' if not _finite(m[k]) else f'{m[k]:.3f}') if k != 'fell'
                     else str(m[k]) for k in keys]
            floor = runs['ideal'][name][rate]['tracking_rms_deg']
            floor_text = f'{floor:.3f}' if _finite(floor) else '-'
            for io in diagnoses:
                d = runs[io][name][rate]
                floor_text += (f' | {d["fell"]}, {d["max_tilt_deg"]:.2f}, '
                               f'{d["rms_tilt_deg"]:.3f}')
            print(f'| {name} | {rate:.0f} | ' + ' | '.join(cells) + f' | {floor_text} |')
    chosen = None
    for rate in rates:
        meets, reasons = verdicts[rate]
        radius = radii[rate]
        text = (f'worst radius {radius["radius"]:.4f} ({radius["mode"]}, {radius["case"]})'
                if radius['radius'] is not None else f'radius n/a: {radius["why"]}')
        print(f'{rate:.0f} Hz: {"meets" if meets else "misses"} the targets; {text}')
        for reason in reasons[:8]:
            print(f'    {reason}')
        if meets and chosen is None:
            chosen = rate
    print(f'chosen: {chosen:.0f} Hz' if chosen else 'chosen: none meets the rule')
    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    with open(args.json, 'w') as out:
        json.dump({'bench': 'control_rate', 'commit': provenance.commit(ROOT) or 'unknown',
                   'rates_hz': rates, 'seeds': seeds, 'chosen_hz': chosen,
                   'settings': list(args.set),
                   'relative_tolerance': RELATIVE_TOLERANCE, 'slack': FIGURES,
                   'runs': {io: {n: {str(r): m for r, m in per.items()}
                                 for n, per in by.items()} for io, by in runs.items()},
                   'runs_per_seed': {io: {n: {str(r): {str(k): m for k, m in ms.items()}
                                              for r, ms in per.items()}
                                          for n, per in by.items()}
                                     for io, by in per_seed.items()},
                   'verdicts': {str(r): {'meets': v[0], 'reasons': v[1]}
                                for r, v in verdicts.items()},
                   'radii': {str(r): v for r, v in radii.items()}}, out, indent=2)
        out.write('\n')
    print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
