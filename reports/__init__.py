"""Calibration certificates: PDF for people, JSON for machines, firmware coefficients."""
