"""
Generated closed-form vehicle dynamics: do not edit by hand.

Written by tools/derive_dynamics.py from the energies of model.md (aggregated
form, proved equal to the per-part form there). Arguments: s_th, c_th = sin and
cos of the tilt, q the payload stroke Q, the four rates dL', dR', theta', Q'
and the constants tuple k = (rw, track, mw, jw, jwz, jm, g, mb, mm, a1, a2, b1, jp, jz).
"""


def mass_and_bias(s_th, c_th, q, dld, drd, thd, qd, k):
    """Return M's ten upper-triangle entries (row-major) then h's four terms."""
    rw, track, mw, jw, jwz, jm, g, mb, mm, a1, a2, b1, jp, jz, = k
    a1q = a1 + mm*q
    bq = b1 + mm*q
    a2q = a2 + (b1 + bq)*q
    phid = rw*(drd - dld)/track
    x0 = rw**2
    x1 = track**(-2)
    x2 = 2*jwz*x1
    x3 = s_th**2
    x4 = x1*x3
    x5 = a2q*x4
    x6 = c_th**2*jz*x1
    x7 = jp*x4
    x8 = jm + jw + (1/4)*mb*x0 + mw*x0 + x0*x2 + x0*x5 + x0*x6 + x0*x7
    x9 = (1/2)*rw
    x10 = a1q*c_th*x9 - jm
    x11 = mm*s_th*x9
    x12 = a2q + jp
    x13 = thd**2
    x14 = a1q*s_th
    x15 = (1/2)*x13*x14
    x16 = c_th*thd
    x17 = 2*phid*s_th*(a2q*x16 + bq*qd*s_th + jp*x16 - jz*x16)/track
    x18 = phid**2
    return (
        x8,
        x0*((1/4)*mb - x2 - x5 - x6 - x7),
        x10,
        x11,
        x8,
        x10,
        x11,
        2*jm + x12,
        0,
        mm,
        rw*(c_th*mm*qd*thd - x15 - x17),
        rw*(mm*qd*x16 - x15 + x17),
        2*bq*qd*thd - c_th*s_th*x18*(-jz + x12) - g*x14,
        -bq*x13 - bq*x18*x3 + c_th*g*mm,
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
