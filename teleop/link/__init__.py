"""The zenoh link between master and slave (see docs/link.md).

- :class:`MasterLink` / :class:`SlaveLink`: one per node; claim, commands,
  heartbeats, feedback, events, status, liveliness, latency statistics.
- the sans-IO parts (claim arbiter, heartbeat monitor, key expressions,
  stream statistics, message codec) live in :mod:`teleop.protocol`.
- :func:`zenoh_config` / :func:`open_session`: a zenoh session from the
  shared :class:`~teleop.transport_options.TransportOptions`.
"""

from teleop.link.base import ClaimRefused, LinkError, default_node_id, local_clock, wire_clock
from teleop.link.config import free_tcp_endpoint, open_session, zenoh_config
from teleop.link.master import MasterLink
from teleop.link.slave import MasterInputs, SlaveLink

__all__ = [
    "ClaimRefused",
    "LinkError",
    "MasterInputs",
    "MasterLink",
    "SlaveLink",
    "default_node_id",
    "free_tcp_endpoint",
    "local_clock",
    "open_session",
    "wire_clock",
    "zenoh_config",
]
