"""Turntable (Modbus) and probe (serial) drivers, device profiles, and simulators that
speak the same wire protocols. Knows nothing of calibration."""
