"""The studies layer: lockstep closed-loop sessions (scripted operators, the slave core and the simulated rig),
campaigns, the in-process full chain and the fault injections.

Studies may import any package of the project; the real-time runtime (the slave and master nodes,
``plant``, ``haptics`` devices) never imports them (tests/test_layers.py)."""

from teleop.studies.lockstep import INJECTIONS, Injection, RunResult, SessionSpec, run_session

__all__ = ["INJECTIONS", "Injection", "RunResult", "SessionSpec", "run_session"]
