"""The seed's kinematics and azimuth model, the sensor error model, the fitter and
verification. Pure numpy/scipy; no I/O; imports none of the other magbench packages."""
