#!/usr/bin/env python3
"""
Derive the vehicle's equations of motion from the energies of doc/model.md with sympy.

Two Lagrangians are built:

* the per-part one, written term by term from doc/model.md (five body
  parts, each with its own v_i^2, pitch and yaw inertia; wheels; motor rotors), and
* an aggregated one in a handful of constants (body mass, sum m_i r_i, sum m_i r_i^2
  as polynomials in Q, summed inertias), which is what the shipped code evaluates
  because it needs far fewer operations per step.

`check_aggregation()` proves symbolically that the two are identical. The aggregated
M(q) and h(q, qd) (M qdd + h = tau, gravity in h) are then printed as straight-line
Python into twowheel_ros/model/dynamics_generated.py.

Usage:
    python tools/derive_dynamics.py            # regenerate, print the diff status
    python tools/derive_dynamics.py --check    # exit 1 if the shipped file differs
"""

import argparse
import os
import re
import sys

import sympy as sp

HERE = os.path.dirname(os.path.abspath(__file__))
TARGET = os.path.join(os.path.dirname(HERE), 'twowheel_ros', 'model', 'dynamics_generated.py')

# Generalised coordinates and rates.
dl, dr, th, q = sp.symbols('dl dr th q', real=True)
dld, drd, thd, qd = sp.symbols('dld drd thd qd', real=True)
COORDS = (dl, dr, th, q)
RATES = (dld, drd, thd, qd)

# Physical parameters of doc/model.md.
rw, track, mw, jw, jwz, jm, g = sp.symbols('rw track mw jw jwz jm g', positive=True)
mc, lc, jc, jcz = sp.symbols('mc lc jc jcz', positive=True)
ml, ll, jl, jlz = sp.symbols('ml ll jl jlz', positive=True)
ma, ja, jaz = sp.symbols('ma ja jaz', positive=True)
mu, lu, ju, juz = sp.symbols('mu lu ju juz', positive=True)
mp, jpay, jpayz = sp.symbols('mp jpay jpayz', positive=True)

# Aggregated constants (see aggregate_constants in twowheel_ros/model/dynamics.py):
# Mb = sum m_i, Mm = Mu + M (the parts the actuator slides), a1 = sum m_i r_i(0),
# a2 = sum m_i r_i(0)^2, b1 = sum over the moving parts of m_i r_i(0),
# Jp = sum J_i (pitch), Jz = sum Jz_i (yaw).
mb, mm, a1, a2, b1, jp, jz = sp.symbols('mb mm a1 a2 b1 jp jz', real=True)
AGG_ARGS = (rw, track, mw, jw, jwz, jm, g, mb, mm, a1, a2, b1, jp, jz)

# Symbols the generated code uses for sin(theta) and cos(theta), for the axle speed
# s' and yaw rate phi', and for A1(Q) = a1 + Mm Q, A2(Q) = a2 + 2 b1 Q + Mm Q^2 and
# B(Q) = b1 + Mm Q = A2'(Q) / 2.
sym_s, sym_c = sp.symbols('s_th c_th', real=True)
sym_sd, sym_phid = sp.symbols('sd phid', real=True)
sym_a1, sym_a2, sym_b = sp.symbols('a1q a2q bq', real=True)
fun_a1 = sp.Function('A1')(q)
fun_a2 = sp.Function('A2')(q)


def kinematics():
    """Return (s', phi') of doc/model.md: axle speed and yaw rate from the wheel rates."""
    sd = rw * (dld + drd) / 2
    phid = rw * (drd - dld) / track
    return sd, phid


def wheel_and_motor_energy():
    """Return the wheel and rotor kinetic energy of doc/model.md (shared by both forms)."""
    _, phid = kinematics()
    return (sp.Rational(1, 2) * mw * rw**2 * (dld**2 + drd**2)
            + sp.Rational(1, 2) * jw * (dld**2 + drd**2)
            + jwz * phid**2
            + sp.Rational(1, 2) * jm * ((dld - thd)**2 + (drd - thd)**2))


def body_parts():
    """Return doc/model.md's body table: (mass, r, r', pitch inertia, yaw inertia)."""
    return (
        (mc, lc, 0, jc, jcz),
        (ml, ll, 0, jl, jlz),
        (ma, 2 * ll, 0, ja, jaz),
        (mu, 2 * ll + lu + q, qd, ju, juz),
        (mp, 2 * ll + 2 * lu + q, qd, jpay, jpayz),
    )


def lagrangian_parts():
    """Return (T, V) written part by part exactly as in doc/model.md."""
    sd, phid = kinematics()
    t_kin = wheel_and_motor_energy()
    v_pot = 0
    for m, r, rd, j_i, jz_i in body_parts():
        v2 = ((sd + rd * sp.sin(th) + r * thd * sp.cos(th))**2
              + (phid * r * sp.sin(th))**2
              + (rd * sp.cos(th) - r * thd * sp.sin(th))**2)
        t_kin += (sp.Rational(1, 2) * m * v2 + sp.Rational(1, 2) * j_i * thd**2
                  + sp.Rational(1, 2) * (j_i * sp.sin(th)**2 + jz_i * sp.cos(th)**2) * phid**2)
        v_pot += g * sp.cos(th) * m * r
    return t_kin, v_pot


def aggregate_values():
    """Return {aggregate symbol: its value in the per-part parameters}."""
    parts = body_parts()
    at0 = {q: 0}
    return {
        mb: sum(p[0] for p in parts),
        mm: mu + mp,
        a1: sum(p[0] * p[1] for p in parts).subs(at0),
        a2: sum(p[0] * p[1]**2 for p in parts).subs(at0),
        b1: sum(p[0] * p[1] for p in parts if p[2] != 0).subs(at0),
        jp: sum(p[3] for p in parts),
        jz: sum(p[4] for p in parts),
    }


def lagrangian_aggregated(symbolic_a=False):
    """
    Return (T, V) in the aggregated constants (exactly equal to the per-part form).

    With r_i' = Q' for the moving parts, sum m_i v_i^2 expands to
    Mb s'^2 + 2 Mm s' Q' sin + 2 A1 s' th' cos + Mm Q'^2 + A2 (th'^2 + phi'^2 sin^2),
    where A1(Q) = a1 + Mm Q and A2(Q) = a2 + 2 b1 Q + Mm Q^2. With `symbolic_a`,
    A1 and A2 stay undefined functions of Q (for compact generated code).
    """
    sd, phid = kinematics()
    if symbolic_a:
        a1q, a2q = fun_a1, fun_a2
    else:
        a1q = a1 + mm * q
        a2q = a2 + 2 * b1 * q + mm * q**2
    sn, cs = sp.sin(th), sp.cos(th)
    t_kin = (wheel_and_motor_energy()
             + sp.Rational(1, 2) * mb * sd**2 + mm * sd * qd * sn + a1q * sd * thd * cs
             + sp.Rational(1, 2) * mm * qd**2 + sp.Rational(1, 2) * (a2q + jp) * thd**2
             + sp.Rational(1, 2) * ((a2q + jp) * sn**2 + jz * cs**2) * phid**2)
    v_pot = g * cs * a1q
    return t_kin, v_pot


def check_aggregation():
    """Return True if the aggregated Lagrangian equals the per-part one identically."""
    t_parts, v_parts = lagrangian_parts()
    t_agg, v_agg = lagrangian_aggregated()
    values = aggregate_values()
    dt = sp.expand(t_agg.subs(values) - t_parts)
    dv = sp.expand(v_agg.subs(values) - v_parts)
    return sp.simplify(dt) == 0 and sp.simplify(dv) == 0


def equations_of_motion(t_kin, v_pot):
    """
    Return (M, h) with M qdd + h = tau from Lagrange's equations.

    d/dt dT/dqd_j = sum_k d2T/dqd_j dqd_k qdd_k + sum_k d2T/dqd_j dq_k qd_k, so
    h_j = sum_k d2T/dqd_j dq_k qd_k - dT/dq_j + dV/dq_j.
    """
    n = len(COORDS)
    momenta = [sp.diff(t_kin, v) for v in RATES]
    mass = sp.Matrix(n, n, lambda j, k: sp.expand(sp.diff(momenta[j], RATES[k])))
    h = []
    for j in range(n):
        hj = sum(sp.diff(momenta[j], COORDS[k]) * RATES[k] for k in range(n))
        hj += -sp.diff(t_kin, COORDS[j]) + sp.diff(v_pot, COORDS[j])
        h.append(sp.expand(hj))
    return mass, sp.Matrix(h)


def _compact(expr):
    """Rewrite in sin/cos symbols, A1, A2, B and, for rates, s' and phi'."""
    expr = expr.subs({sp.Derivative(fun_a1, q): mm, sp.Derivative(fun_a2, q): 2 * sym_b})
    expr = expr.subs({fun_a1: sym_a1, fun_a2: sym_a2, sp.sin(th): sym_s, sp.cos(th): sym_c})
    # dL' = s'/Rw - H phi'/(2 Rw), dR' = s'/Rw + H phi'/(2 Rw).
    expr = expr.subs({dld: sym_sd / rw - track * sym_phid / (2 * rw),
                      drd: sym_sd / rw + track * sym_phid / (2 * rw)}, simultaneous=True)
    expr = sp.expand(expr)
    return sp.collect(expr, [sym_sd, sym_phid, thd, qd, g], evaluate=True)


# The ten independent entries of the symmetric M, row-major upper triangle.
M_ENTRIES = ((0, 0), (0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3), (2, 2), (2, 3), (3, 3))


def generate_source():
    """Return the text of twowheel_ros/model/dynamics_generated.py."""
    t_kin, v_pot = lagrangian_aggregated(symbolic_a=True)
    mass, h = equations_of_motion(t_kin, v_pot)
    m_exprs = [_compact(mass[j, k]) for j, k in M_ENTRIES]
    h_exprs = [_compact(h[j]) for j in range(4)]
    e_expr = _compact(t_kin + v_pot)
    folded, constants = _fold_constants(m_exprs + h_exprs)
    args = ', '.join(str(a) for a in AGG_ARGS)
    names = ', '.join(str(c) for c in FOLD_HEAD + tuple(sym for sym, _ in constants))
    out = [
        '"""',
        'Generated closed-form vehicle dynamics: do not edit by hand.',
        '',
        'Written by tools/derive_dynamics.py from the energies of model.md (aggregated',
        'form, proved equal to the per-part form there). Arguments: s_th, c_th = sin and',
        "cos of the tilt, q the payload stroke Q, the four rates dL', dR', theta', Q',",
        f'and either the constants tuple k = ({args})',
        'or, for mass_and_bias, the tuple mass_bias_constants(k) folded from it once per',
        'vehicle so that each evaluation does only the state-dependent work.',
        '"""',
        '',
        '',
        'def mass_bias_constants(k):',
        '    """Return the folded constants tuple that mass_and_bias takes."""',
        f'    {args}, = k',
    ]
    out += _cse_body([sp.Tuple(*(FOLD_HEAD_VALUES + tuple(v for _, v in constants)))],
                     tuple_return=True)
    out += ['', '',
            'def mass_and_bias(s_th, c_th, q, dld, drd, thd, qd, c):',
            '    """Return M\'s ten upper-triangle entries (row-major) then h\'s four terms."""']
    out += _unpack_lines(names, 'c')
    out += _body(folded, _FOLDED_PREAMBLE)
    out += ['', '', 'def energy_terms(s_th, c_th, q, dld, drd, thd, qd, k):',
            '    """Return the total energy T + V, J."""',
            f'    {args}, = k']
    out += _body([e_expr], _PREAMBLE)
    return '\n'.join(out) + '\n'


# Constants the folded mass_and_bias needs by name (for its preamble), and their values.
fold_rw_per_track = sp.Symbol('rw_per_track')
FOLD_HEAD = (a1, mm, b1, a2, fold_rw_per_track)
FOLD_HEAD_VALUES = (a1, mm, b1, a2, rw / track)
STATE_GENS = (sym_s, sym_c, sym_a1, sym_a2, sym_b, q, sym_sd, sym_phid, thd, qd)


def _fold_constants(exprs):
    """
    Rewrite each expression as a polynomial in the state with one symbol per coefficient.

    Returns (new expressions, [(symbol, coefficient expression)]); a coefficient equal
    to an earlier one (or to its negative) reuses that symbol.
    """
    table = {}
    constants = []
    out = []
    for expr in exprs:
        poly = sp.Poly(expr, *STATE_GENS)
        new = sp.Integer(0)
        for monom, coeff in poly.terms():
            coeff = sp.sympify(coeff)
            if coeff.is_number:
                factor = coeff
            elif -coeff in table:
                factor = -table[-coeff]
            else:
                if coeff not in table:
                    sym = sp.Symbol(f'k{len(constants)}')
                    table[coeff] = sym
                    constants.append((sym, coeff))
                factor = table[coeff]
            term = factor
            for gen, power in zip(STATE_GENS, monom):
                term *= gen**power
            new += term
        out.append(new)
    return out, constants


_PREAMBLE = (
    ('a1q', '    a1q = a1 + mm*q'),
    ('bq', '    bq = b1 + mm*q'),
    ('a2q', '    a2q = a2 + (b1 + bq)*q'),
    ('sd', '    sd = rw*(dld + drd)/2'),
    ('phid', '    phid = rw*(drd - dld)/track'),
)
_FOLDED_PREAMBLE = (
    ('a1q', '    a1q = a1 + mm*q'),
    ('bq', '    bq = b1 + mm*q'),
    ('a2q', '    a2q = a2 + (b1 + bq)*q'),
    ('phid', '    phid = rw_per_track*(drd - dld)'),
)


def _body(exprs, preamble):
    """Return the function body: the needed preamble lines, then the cse'd expressions."""
    lines = _cse_body(exprs)
    text = '\n'.join(lines)
    used = set()
    for name, line in reversed(preamble):
        # A preamble name is needed if the body or a later needed preamble line uses it.
        later = '\n'.join(pre for n, pre in preamble if n in used)
        if _uses(text + '\n' + later, name):
            used.add(name)
    return [line for name, line in preamble if name in used] + lines


def _uses(text, name):
    """Return True if `name` appears on a right-hand side in `text`."""
    rhs = '\n'.join(line.split(' = ', 1)[1] if ' = ' in line else line
                    for line in text.splitlines())
    return re.search(r'(?<![A-Za-z0-9_])' + name + r'(?![A-Za-z0-9_])', rhs) is not None


def _cse_body(exprs, tuple_return=False):
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols('x'), optimizations='basic')
    lines = []
    for sym, val in replacements:
        lines += _wrap(f'    {sym} = ', _py(val), '')
    if tuple_return:
        lines.append('    return (')
        for expr in reduced[0]:
            lines += _wrap('        ', _py(expr), ',')
        lines.append('    )')
    elif len(reduced) == 1:
        lines += _wrap('    return ', _py(reduced[0]), '')
    else:
        lines.append('    return (')
        for expr in reduced:
            lines += _wrap('        ', _py(expr), ',')
        lines.append('    )')
    return lines


def _unpack_lines(names, source, width=95):
    """Return `name, ..., = source` lines, wrapped in parentheses when long."""
    line = f'    {names}, = {source}'
    if len(line) <= width:
        return [line]
    lines = ['    (']
    current = '        '
    for name in names.split(', '):
        piece = name + ','
        if len(current) + len(piece) + 1 > width:
            lines.append(current.rstrip())
            current = '        '
        current += piece + ' '
    lines.append(current.rstrip())
    lines.append(f'    ) = {source}')
    return lines


def _wrap(prefix, text, suffix, width=95):
    """Break a long expression at top-level + and - into a parenthesised block."""
    if len(prefix) + len(text) + len(suffix) <= width:
        return [prefix + text + suffix]
    terms = []
    depth = 0
    start = 0
    for i, ch in enumerate(text):
        if ch in '([':
            depth += 1
        elif ch in ')]':
            depth -= 1
        elif depth == 0 and i > 0 and text[i - 1] == ' ' and ch in '+-' and text[i + 1] == ' ':
            terms.append(text[start:i - 1])
            start = i
    terms.append(text[start:])
    indent = ' ' * (len(prefix) - len(prefix.lstrip()) + 4)
    lines = [prefix + '(']
    for term in terms:
        if len(indent) + len(term) > width:
            raise RuntimeError(f'cannot wrap a term of {len(term)} characters: {term}')
        lines.append(indent + term)
    lines.append(' ' * (len(indent) - 4) + ')' + suffix)
    return lines


def _py(expr):
    text = sp.pycode(expr)
    if 'math.' in text:
        raise RuntimeError(f'generated code must not call math: {text}')
    return text


def main(argv=None):
    """Regenerate the dynamics module, or check that the shipped one is current."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--check', action='store_true',
                        help='do not write; exit 1 if the shipped file differs')
    args = parser.parse_args(argv)
    if not check_aggregation():
        print('aggregated Lagrangian differs from the per-part one', file=sys.stderr)
        return 1
    text = generate_source()
    try:
        with open(TARGET, 'r', encoding='utf-8') as stream:
            shipped = stream.read()
    except OSError:
        shipped = None
    if args.check:
        same = shipped == text
        print('dynamics_generated.py is ' + ('current' if same else 'OUT OF DATE'))
        return 0 if same else 1
    with open(TARGET, 'w', encoding='utf-8') as stream:
        stream.write(text)
    print(f'wrote {TARGET} ({"unchanged" if shipped == text else "changed"})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
