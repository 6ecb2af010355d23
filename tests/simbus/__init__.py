"""Tests of sim/bus: the simulated CANopen nodes, the bus transports, the EDS from the DBC."""
