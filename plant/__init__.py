"""The interface to the real rig: axis drive over MAVLink 2, force sensor.

- :mod:`plant.interface` -- the values every plant (real or simulated) exchanges with the slave;
- :mod:`plant.dialect` -- the MAVLink 2 dialect (``fracture_rig.xml``, generated with mavgen)
  and :mod:`plant.dialect.convert`, the conversions to the interface types;
- :mod:`plant.link` -- :class:`~plant.link.PlantLink`, the slave's rig connection (UDP / serial);
- :mod:`plant.endpoint`, :mod:`plant.transport` -- framing, signing check, counters; sockets;
- :mod:`plant.signing`, :mod:`plant.tlog`, :mod:`plant.netft`, :mod:`plant.mavlogdump`.

See docs/protocol.md.
"""
