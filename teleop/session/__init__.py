"""Closed-loop sessions: scripted operators, the slave core and the simulated rig in lockstep."""

from teleop.session.lockstep import INJECTIONS, Injection, RunResult, SessionSpec, run_session
from teleop.session.operators import OPERATORS, OperatorProfile, make_operator

__all__ = ["INJECTIONS", "OPERATORS", "Injection", "OperatorProfile", "RunResult", "SessionSpec", "make_operator",
           "run_session"]
