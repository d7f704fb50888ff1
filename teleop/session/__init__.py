"""Closed-loop sessions: scripted operators, the slave core and the simulated rig in lockstep."""

from teleop.session.lockstep import INJECTIONS, Injection, RunResult, SessionSpec, run_session

__all__ = ["INJECTIONS", "Injection", "RunResult", "SessionSpec", "run_session"]
