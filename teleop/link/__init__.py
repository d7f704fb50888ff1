"""The zenoh link between master and slave (see docs/link.md).

- :class:`MasterLink` / :class:`SlaveLink`: one per node; claim, commands,
  heartbeats, feedback, events, status, liveliness, latency statistics.
- :class:`RigKeys`: the key expressions ``fracture/<rig_id>/…``.
- :func:`zenoh_config` / :func:`open_session`: a zenoh session from the
  shared :class:`~teleop.transport_options.TransportOptions`.
"""

from teleop.link.base import ClaimRefused, LinkError, default_node_id, local_clock, wire_clock
from teleop.link.claim import ClaimArbiter, ClaimDecision
from teleop.link.config import free_tcp_endpoint, open_session, zenoh_config
from teleop.link.heartbeat import HEARTBEAT_PERIOD_S, HeartbeatMonitor, HeartbeatView
from teleop.link.keys import RigKeys
from teleop.link.master import MasterLink
from teleop.link.slave import MasterInputs, SlaveLink
from teleop.link.stats import StreamStats, StreamSummary

__all__ = [
    "HEARTBEAT_PERIOD_S",
    "ClaimArbiter",
    "ClaimDecision",
    "ClaimRefused",
    "HeartbeatMonitor",
    "HeartbeatView",
    "LinkError",
    "MasterInputs",
    "MasterLink",
    "RigKeys",
    "SlaveLink",
    "StreamStats",
    "StreamSummary",
    "default_node_id",
    "free_tcp_endpoint",
    "local_clock",
    "open_session",
    "wire_clock",
    "zenoh_config",
]
