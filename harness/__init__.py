"""Harnesses that couple the plant's simulator and the FC's estimator + cascade in one process,
without sockets or MAVLink: for control-law tests and quick studies. Not part of any of the three
processes; the scenarios themselves fly the real stack (`ground scenario`)."""
