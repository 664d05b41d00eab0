"""
What a commissioning session writes: calibration.yaml, vehicle.yaml, node parameters, report.md.

`Findings` gathers, step by step, the calibration, the changes to the vehicle file
(attribute -> value) and the report's sections (text lines and figures). `write_all`
writes into the output folder:

- `calibration.yaml` (`calibration.py`), which the nodes load at start;
- `vehicle.yaml`: the prior vehicle file with the measured values put in, each
  changed line marked with what it was; the prior's comments are kept;
- `commission_params.yaml`: the node parameters that load both (md25_driver,
  sca3000_imu, balance_controller, sim) for `--ros-args --params-file`;
- `report.md`: every figure with its uncertainty, the figures' PNGs, and the LQR
  gains redesigned from the proposed file next to the prior's.
"""

import dataclasses
import datetime
import os
import re

from twowheel_ros.commission.calibration import Calibration
from twowheel_ros.commission.calibration import write_calibration
from twowheel_ros.model.vehicle import yaml_key_of
import yaml


@dataclasses.dataclass
class Section:
    """One step's part of the report."""

    title: str
    lines: list
    figures: list = dataclasses.field(default_factory=list)
    ok: bool = True
    table: list = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class Findings:
    """Everything a session found so far."""

    prior: object
    calibration: Calibration = dataclasses.field(default_factory=Calibration)
    vehicle_changes: dict = dataclasses.field(default_factory=dict)
    sections: list = dataclasses.field(default_factory=list)

    def proposed(self):
        """Return the prior VehicleParams with the changes (validated)."""
        return self.prior.replace(**self.vehicle_changes)


def _format(value):
    return f'{float(value):.6g}'


def rewrite_vehicle_text(text, old, changes, note):
    """
    Return the vehicle file `text` with the changed keys' values replaced.

    Each changed line keeps its comment after a note of the old value; a key the file
    lacks (an optional one) is added at the end of its section (or a new section).
    """
    lines = text.splitlines()
    for attr, value in changes.items():
        section, key = yaml_key_of(attr)
        start = next((i for i, line in enumerate(lines) if line.rstrip() == f'{section}:'),
                     None)
        if start is None:
            lines += ['', f'{section}:']
            start = len(lines) - 1
        end = start + 1
        while end < len(lines) and (lines[end].startswith(' ') or not lines[end].strip()):
            end += 1
        pattern = re.compile(rf'^(\s+){re.escape(key)}:\s*[^#\s]+\s*(#.*)?$')
        was = _format(getattr(old, attr))
        for i in range(start + 1, end):
            match = pattern.match(lines[i])
            if match:
                comment = (match.group(2) or '#').lstrip('#').strip()
                lines[i] = (f'{match.group(1)}{key}: {_format(value)}  # {note} (was {was}).'
                            + (f' {comment}' if comment else ''))
                break
        else:
            insert = end
            while insert > start + 1 and not lines[insert - 1].strip():
                insert -= 1
            lines.insert(insert, f'  {key}: {_format(value)}  # {note} (was {was}).')
    return '\n'.join(lines) + '\n'


# The nodes that read the drivers the calibration corrects (the tilt estimator, and so
# the trim, runs where the accelerometer is read; sim applies the accelerometer part).
CALIBRATED_NODES = ('md25_driver', 'sca3000_imu', 'sim')


def node_params(out_dir, vehicle_path, calibration_path):
    """Return the node parameter document that loads the written files."""
    out = {}
    for name in ('md25_driver', 'sca3000_imu', 'balance_controller', 'sim'):
        params = {'vehicle_params_file': vehicle_path}
        if name in CALIBRATED_NODES:
            params['calibration_file'] = calibration_path
        out[f'/**/{name}'] = {'ros__parameters': params}
    return out


def gains_table(prior, proposed):
    """Return markdown lines: the LQR gains at the bottom of the stroke, prior vs proposed."""
    from twowheel_ros.control.control_loop import CONTROL_PERIOD_S
    from twowheel_ros.control.gain_design import design_gains
    import numpy as np
    old, poles_old, _ = design_gains(prior, 0.0)
    new, poles_new, _ = design_gains(proposed, 0.0)
    lines = ['| gain (Q = 0) | prior vehicle file | proposed vehicle file |', '|---|---|---|']
    for name, value in old.as_dict().items():
        lines.append(f'| {name} | {value:.4g} | {new.as_dict()[name]:.4g} |')
    slowest = [float(np.max((np.log(p.astype(complex)) / CONTROL_PERIOD_S).real))
               for p in (poles_old, poles_new)]
    lines.append(f'| slowest common-mode pole (1/s) | {slowest[0]:.2f} | {slowest[1]:.2f} |')
    return lines


def write_all(findings, out_dir, prior_path, confirm_overwrite=None):
    """Write the four outputs; return their paths (dict)."""
    os.makedirs(out_dir, exist_ok=True)
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')
    cal_path = os.path.abspath(os.path.join(out_dir, 'calibration.yaml'))
    write_calibration(findings.calibration, cal_path,
                      header=f'twowheel_commission, {stamp}; prior: {prior_path}\n'
                             f'Loaded by the nodes through their calibration_file '
                             f'parameter.')
    vehicle_path = os.path.abspath(os.path.join(out_dir, 'vehicle.yaml'))
    if os.path.exists(vehicle_path) and os.path.samefile(vehicle_path, prior_path):
        if confirm_overwrite is None or not confirm_overwrite(vehicle_path):
            vehicle_path = os.path.abspath(os.path.join(out_dir, 'vehicle.proposed.yaml'))
    with open(prior_path, 'r', encoding='utf-8') as stream:
        prior_text = stream.read()
    text = rewrite_vehicle_text(prior_text, findings.prior, findings.vehicle_changes,
                                f'measured by twowheel_commission {stamp}')
    with open(vehicle_path, 'w', encoding='utf-8') as stream:
        stream.write(text)
    params_path = os.path.abspath(os.path.join(out_dir, 'commission_params.yaml'))
    with open(params_path, 'w', encoding='utf-8') as stream:
        stream.write('# Node parameters that load the commissioned files:\n'
                     '#   ros2 run twowheel_ros <node> --ros-args --params-file '
                     'commission_params.yaml\n')
        yaml.safe_dump(node_params(out_dir, vehicle_path, cal_path), stream, sort_keys=False)
    report_path = os.path.abspath(os.path.join(out_dir, 'report.md'))
    with open(report_path, 'w', encoding='utf-8') as stream:
        stream.write(report_text(findings, prior_path, vehicle_path, stamp))
    return {'calibration': cal_path, 'vehicle': vehicle_path, 'params': params_path,
            'report': report_path}


def report_text(findings, prior_path, vehicle_path, stamp):
    """Return report.md."""
    out = [f'# Commissioning report ({stamp})', '',
           f'Prior vehicle file: `{prior_path}`. Proposed vehicle file: `{vehicle_path}`.',
           'Uncertainties are one standard deviation.', '']
    for section in findings.sections:
        out += [f'## {section.title}{"" if section.ok else " (FAILED)"}', '']
        if section.table:
            out += section.table + ['']
        out += [f'- {line}' for line in section.lines]
        for figure in section.figures:
            out += ['', f'![{section.title}]({os.path.basename(figure)})']
        out.append('')
    if findings.vehicle_changes:
        out += ['## Vehicle file changes', '', '| key | prior | proposed |', '|---|---|---|']
        for attr, value in findings.vehicle_changes.items():
            section, key = yaml_key_of(attr)
            out.append(f'| {section}.{key} | {_format(getattr(findings.prior, attr))} | '
                       f'{_format(value)} |')
        out.append('')
        try:
            out += ['## Balance gains redesigned from the proposed file', '']
            out += gains_table(findings.prior, findings.proposed())
        except ValueError as err:
            out.append(f'The gain design refused the proposed file: {err}')
        out.append('')
    out += ['## Calibration record', '', '```yaml',
            yaml.safe_dump(findings.calibration.to_yaml_dict(), sort_keys=False).rstrip(),
            '```', '']
    return '\n'.join(out)
