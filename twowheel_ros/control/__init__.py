"""Estimation and control: tilt filter, laws, gain design, supervisor, references."""
