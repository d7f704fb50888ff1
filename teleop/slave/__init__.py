"""The slave: admittance control of the axis, the collision clamp and the safety supervisor.

Public API::

    from teleop.slave import SlaveConfig, SlaveCore, SlaveOutput, load_config
    core = SlaveCore(SlaveConfig())
    out = core.step(t_s, operator_command, heartbeat, telemetry)   # -> SlaveOutput

See docs/safety.md (state machine, fault table) and docs/stability.md (the proof).
"""

from teleop.slave.config import (
    AdmittanceParams,
    ClampParams,
    EstimatorParams,
    LimitParams,
    SlaveConfig,
    WatchdogParams,
    load_config,
)
from teleop.slave.core import SlaveCore, SlaveOutput
from teleop.slave.faults import FAULTS, Fault, Reaction

__all__ = [
    "FAULTS",
    "AdmittanceParams",
    "ClampParams",
    "EstimatorParams",
    "Fault",
    "LimitParams",
    "Reaction",
    "SlaveConfig",
    "SlaveCore",
    "SlaveOutput",
    "WatchdogParams",
    "load_config",
]
