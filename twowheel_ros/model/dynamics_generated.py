"""
Generated closed-form vehicle dynamics: do not edit by hand.

Written by tools/derive_dynamics.py from the energies of model.md (aggregated
form, proved equal to the per-part form there). Arguments: s_th, c_th = sin and
cos of the tilt, q the payload stroke Q, the four rates dL', dR', theta', Q',
and either the constants tuple k = (rw, track, mw, jw, jwz, jm, g, mb, mm, a1, a2, b1, jp, jz)
or, for mass_and_bias, the tuple mass_bias_constants(k) folded from it once per
vehicle so that each evaluation does only the state-dependent work.
"""


def mass_bias_constants(k):
    """Return the folded constants tuple that mass_and_bias takes."""
    rw, track, mw, jw, jwz, jm, g, mb, mm, a1, a2, b1, jp, jz, = k
    x0 = rw/track
    x1 = rw**2
    x2 = track**2
    x3 = 1/x2
    x4 = x1*x3
    x5 = 4*x2
    x6 = 8*jwz
    x7 = mb*x2
    x8 = (1/2)*rw
    x9 = 2*x0
    x10 = jp - jz
    x11 = x10*x9
    return (
        a1,
        mm,
        b1,
        a2,
        x0,
        x4,
        jp*x4,
        jz*x4,
        (1/4)*x3*(jm*x5 + jw*x5 + mw*x1*x5 + x1*x6 + x1*x7),
        -1/4*x4*(x6 - x7),
        x8,
        -jm,
        mm*x8,
        2*jm + jp,
        mm,
        -x9,
        -x11,
        mm*rw,
        x11,
        -x10,
        -g,
        g*mm,
    )


def mass_and_bias(s_th, c_th, q, dld, drd, thd, qd, c):
    """Return M's ten upper-triangle entries (row-major) then h's four terms."""
    (
        a1, mm, b1, a2, rw_per_track, k0, k1, k2, k3, k4, k5, k6, k7, k8, k9, k10, k11, k12,
        k13, k14, k15, k16,
    ) = c
    a1q = a1 + mm*q
    bq = b1 + mm*q
    a2q = a2 + (b1 + bq)*q
    phid = rw_per_track*(drd - dld)
    x0 = s_th**2
    x1 = a2q*k0*x0 + c_th**2*k2 + k1*x0
    x2 = k3 + x1
    x3 = a1q*k5
    x4 = c_th*x3 + k6
    x5 = k7*s_th
    x6 = qd*thd
    x7 = thd**2
    x8 = s_th*x3*x7
    x9 = c_th*s_th
    x10 = thd*x9
    x11 = bq*x0
    x12 = k10*phid
    x13 = a2q*x10*x12 + qd*x11*x12
    x14 = phid**2
    x15 = x14*x9
    return (
        x2,
        k4 - x1,
        x4,
        x5,
        x2,
        x4,
        x5,
        a2q + k8,
        0,
        k9,
        c_th*k12*x6 + k11*phid*x10 + x13 - x8,
        c_th*k12*qd*thd + c_th*k13*phid*s_th*thd - x13 - x8,
        a1q*k15*s_th - a2q*x15 + 2*bq*x6 + k14*x15,
        -bq*x7 + c_th*k16 - x11*x14,
    )


def energy_terms(s_th, c_th, q, dld, drd, thd, qd, k):
    """Return the total energy T + V, J."""
    rw, track, mw, jw, jwz, jm, g, mb, mm, a1, a2, b1, jp, jz, = k
    a1q = a1 + mm*q
    bq = b1 + mm*q
    a2q = a2 + (b1 + bq)*q
    sd = rw*(dld + drd)/2
    phid = rw*(drd - dld)/track
    x0 = a1q*c_th
    x1 = 2*jm
    x2 = rw**(-2)
    x3 = jw*x2
    x4 = track**2
    x5 = 2*s_th**2
    return (
        g*x0
        + (1/2)*mm*qd**2
        + (1/4)*phid**2*(a2q*x5 + 2*c_th**2*jz + jm*x2*x4 + jp*x5 + 4*jwz + mw*x4 + x3*x4)
        + (1/2)*sd**2*(mb + 2*mw + x1*x2 + 2*x3)
        + sd*(mm*qd*s_th + thd*x0 - thd*x1/rw)
        + (1/2)*thd**2*(a2q + jp + x1)
    )
