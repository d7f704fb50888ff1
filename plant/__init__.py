"""The interface to the real rig: axis drive over MAVLink 2, force sensor.

:mod:`plant.interface` defines the values every plant (real or simulated)
exchanges with the slave.
"""
