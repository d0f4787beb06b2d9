"""Sensor stage: the ESIM event simulator and the DVS noise model."""
