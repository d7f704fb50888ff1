"""Key expressions of one rig: ``fracture/<rig_id>/…``.

=======================  ======================  ====================================
key                      payload                 direction, rate
=======================  ======================  ====================================
``command``              OperatorCommand         master -> slave, master command rate
``heartbeat/master``     Heartbeat               master -> slave, 100 Hz (slave's 50 ms watchdog)
``heartbeat/slave``      Heartbeat               slave -> master, 100 Hz (master's lost-link cue)
``feedback``             Feedback                slave -> master, slave feedback rate
``events``               CollisionEvent          slave -> master, once per detection
``status``               SafetyStatus            slave -> all, on change and at 10 Hz
``claim``                ClaimRequest/Reply      master -> slave query; the slave's queryable answers
``alive/master/<id>``    liveliness token        one per master session
``alive/slave/<id>``     liveliness token        one per slave session
=======================  ======================  ====================================

Observers (recorders, dashboards) subscribe to ``fracture/<rig_id>/**``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from teleop.core.errors import ConfigError
ROOT = "fracture"
#: rig and node ids: they become zenoh key-expression chunks (no / * $ ? #).
NAME_PATTERN = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


@dataclass(frozen=True, slots=True)
class RigKeys:
    """All key expressions of the rig ``rig_id``."""

    rig_id: str

    def __post_init__(self) -> None:
        if not NAME_PATTERN.match(self.rig_id):
            raise ConfigError(f"rig_id {self.rig_id!r}: use 1-64 letters, digits, '_', '.' or '-'")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.rig_id}"

    @property
    def command(self) -> str:
        return f"{self.prefix}/command"

    @property
    def heartbeat_master(self) -> str:
        return f"{self.prefix}/heartbeat/master"

    @property
    def heartbeat_slave(self) -> str:
        return f"{self.prefix}/heartbeat/slave"

    @property
    def feedback(self) -> str:
        return f"{self.prefix}/feedback"

    @property
    def events(self) -> str:
        return f"{self.prefix}/events"

    @property
    def status(self) -> str:
        return f"{self.prefix}/status"

    @property
    def claim(self) -> str:
        return f"{self.prefix}/claim"

    @property
    def everything(self) -> str:
        return f"{self.prefix}/**"

    def alive(self, role: str, node_id: str = "*") -> str:
        """Liveliness key of a node (``node_id='*'`` to watch every node of a role)."""
        if role not in ("master", "slave"):
            raise ConfigError(f"role {role!r}: expected 'master' or 'slave'")
        if node_id != "*" and not NAME_PATTERN.match(node_id):
            raise ConfigError(f"node_id {node_id!r}: use 1-64 letters, digits, '_', '.' or '-'")
        return f"{self.prefix}/alive/{role}/{node_id}"

    @staticmethod
    def node_of(alive_key: str) -> str:
        """The node id at the end of a liveliness key."""
        return alive_key.rsplit("/", 1)[-1]
