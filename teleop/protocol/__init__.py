"""The kernel's top half: the master-slave protocol, sans-IO.

- :mod:`teleop.protocol.messages`: the wire messages, defined once, versioned.
- :mod:`teleop.protocol.keys`: key expressions ``fracture/<rig_id>/…``.
- :mod:`teleop.protocol.claim`, :mod:`teleop.protocol.auth`: who may command the rig.
- :mod:`teleop.protocol.heartbeat`: the heartbeat watchdog's state.
- :mod:`teleop.protocol.stats`: latency / rate statistics of a stream.
- :mod:`teleop.protocol.credentials`: the file layout of a rig's credentials.

No sockets, sessions or clocks here (time is passed in); :mod:`teleop.link`
wraps these in zenoh. Rule (tests/test_layers.py): modules here import only the
standard library, numpy, :mod:`teleop.core` and each other.
"""
