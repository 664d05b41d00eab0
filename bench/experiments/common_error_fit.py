"""
Experiment: what of a run's common-mode wheel error the reference explains.

    .venv/bin/python bench/experiments/common_error_fit.py RUN_CSV [--from-s 1.0]

Reads a `twowheel_scenario` run.csv and fits the common-mode error (reference minus
true, (L + R) / 2) by least squares on the common reference's angle, rate,
acceleration and jerk (and a constant) after `--from-s`. Prints the RMS of the error,
the RMS left once the fit is taken out (what the reference does not explain: the
standing wander), and the coefficients: the angle's as a fraction (negative: the
wheels move further than the reference), the rate's in seconds (negative: the wheels
lead the reference, positive: they lag), then s^2 and s^3.
"""

import argparse
import math
import sys

import numpy as np

from twowheel_ros.scenarios.run_log import read_run_log_csv


def fit_common_error(log, from_s=1.0):
    """Return (error rms deg, residual rms deg, coefficients (5,)) of a RunLog."""
    t = np.asarray(log.column('t_s'), dtype=float)
    ref = 0.5 * (np.asarray(log.column('ref_left_rad'), dtype=float)
                 + np.asarray(log.column('ref_right_rad'), dtype=float))
    true = 0.5 * (np.asarray(log.column('true_left_rad'), dtype=float)
                  + np.asarray(log.column('true_right_rad'), dtype=float))
    dt = float(t[1] - t[0])
    rate = np.gradient(ref, dt)
    acc = np.gradient(rate, dt)
    jerk = np.gradient(acc, dt)
    keep = t > from_s
    error = (ref - true)[keep]
    basis = np.column_stack([ref, rate, acc, jerk, np.ones_like(ref)])[keep]
    coef, *_ = np.linalg.lstsq(basis, error, rcond=None)
    residual = error - basis @ coef
    return (math.degrees(float(np.sqrt(np.mean(error ** 2)))),
            math.degrees(float(np.sqrt(np.mean(residual ** 2)))), coef)


def main(argv=None):
    """Print the fit of one run.csv."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('run_csv')
    parser.add_argument('--from-s', type=float, default=1.0,
                        help='fit after this time, s (default 1: the start-up)')
    args = parser.parse_args(argv)
    total, left, coef = fit_common_error(read_run_log_csv(args.run_csv), args.from_s)
    print(f'common error rms {total:.3f} deg, unexplained {left:.3f} deg; angle '
          f'{100.0 * coef[0]:.1f} %, rate {coef[1]:.3f} s, acceleration {coef[2]:.4f} s^2, '
          f'jerk {coef[3]:.5f} s^3')
    return 0


if __name__ == '__main__':
    sys.exit(main())
