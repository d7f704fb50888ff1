"""fracture-teleop: master/slave teleoperation of a fracture reduction rig.

This package holds the slave side (admittance controller, collision clamp,
safety supervisor), the zenoh link between master and slave, sessions and the
command-line interface (:mod:`teleop.cli`).
"""

__version__ = "0.1.0"
