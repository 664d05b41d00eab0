"""Commissioning of a built robot: checks, polarity, calibration, trim, identification."""
