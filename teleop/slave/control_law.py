"""Your own control law in the slave's loop: a discrete SISO state-space model, conditioned against windup.

A user law maps the force error ``u = F_cmd − F_load`` (N) to the velocity
setpoint ``y`` (m/s) at the control period ``T``::

    y[k]   = C x[k] + D u[k]
    x[k+1] = A x[k] + B u[k] + L (y_c[k] − y[k])

``y_c`` is the velocity *actually commanded* after every safety stage
(clamp, HOLD, approach envelope, speed and soft limits, rate limits —
:func:`teleop.slave.limits.shape_velocity`); the term ``L (y_c − y)``
conditions the law on it, so it cannot wind up while a limit holds it back.
It vanishes whenever nothing limits (``y_c = y``): then the law runs exactly
as designed, which is what the stability proof analyses.

Choice of ``L`` (the *conditioning*):

- ``D ≠ 0``: **Hanus** (``L = B D⁻¹``). The state becomes the one the law
  would have if its own output had been ``y_c``; the state update is then
  ``x⁺ = (A − B D⁻¹ C) x + B D⁻¹ y_c`` and no longer depends on ``u``. For the
  built-in admittance written as a law (``A = C = α``, ``B = D = β``) this is
  ``x⁺ = y_c``: exactly the built-in law's anti-windup (the state is what was
  commanded). The conditioned dynamics ``A − B D⁻¹ C`` have the law's zeros as
  poles: a law with a zero on or outside the unit circle is refused.
- ``D = 0`` (the output does not react to this period's input): a
  **deadbeat observer** conditioning. ``L`` places every eigenvalue of
  ``A − L C`` at 0 (Ackermann's formula on the observable pair ``(A, C)``),
  so after ``n`` limited periods the state is exactly the one consistent with
  the last ``n`` commanded outputs and inputs — for a first-order law
  ``x⁺ = a x + b u, y = x`` it gives ``x⁺ = a y_c + b u``, the built-in
  recursion delayed by one period. A law whose ``(A, C)`` is not observable
  (reduce it with ``control.minreal``) is refused.

Further requirements, checked by the stability proof
(:func:`teleop.slave.stability.check_stability`), not at load time: the law's
own dynamics decay (spectral radius of ``A`` below 1, so a neutral operator's
zero force error brings the axis to a stop as with the built-in law), it is
passive (``Re Y(e^{jωT}) ≥ 0``), and the closed loop has the required margins
in every environment.

The law as data is :class:`LinearLaw` (frozen, picklable: it travels to
worker processes); the running component is :class:`ConditionedLaw`
(state + step, pure Python: about a microsecond per period for a few
states, see ``benchmarks/control_law.py``). :func:`load_controller` reads
``FILE.py:NAME`` as the command line gives it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from teleop.core.errors import UserError

if TYPE_CHECKING:
    import control

    from teleop.slave.config import AdmittanceParams, SlaveConfig

__all__ = [
    "ConditionedLaw",
    "LinearLaw",
    "builtin_law",
    "load_controller",
    "parse_controller_spec",
]

#: relative tolerance on the law's sampling time against the control period
_DT_RTOL = 1e-9


Matrix = tuple[tuple[float, ...], ...]


def _mat(m: Any) -> Matrix:
    arr = np.atleast_2d(np.asarray(m, dtype=float))
    return tuple(tuple(float(v) for v in row) for row in arr)


@dataclass(frozen=True, slots=True)
class LinearLaw:
    """A discrete SISO law ``u = F_cmd − F_load`` (N) → ``y = v_setpoint`` (m/s), with its conditioning.

    Build with :meth:`from_statespace` (validates and derives the
    conditioning gain) or :func:`builtin_law`; the fields are plain tuples so
    the object is hashable and picklable.
    """

    name: str
    period_s: float
    a: Matrix  #: n × n
    b: tuple[float, ...]  #: n
    c: tuple[float, ...]  #: n
    d: float
    gain: tuple[float, ...]  #: L, n (empty when the conditioning could not be built)
    conditioning: str  #: "hanus", "deadbeat observer" or "none (…reason…)"
    problems: tuple[str, ...] = ()  #: design problems found at load time; the proof refuses them

    @property
    def n_states(self) -> int:
        return len(self.b)

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C, D)`` as 2-D numpy arrays (n×n, n×1, 1×n, 1×1)."""
        n = self.n_states
        return (np.array(self.a, dtype=float).reshape(n, n), np.array(self.b, dtype=float).reshape(n, 1),
                np.array(self.c, dtype=float).reshape(1, n), np.array([[self.d]], dtype=float))

    def statespace(self) -> control.StateSpace:
        """The law as a ``control.StateSpace`` (dt = ``period_s``)."""
        import control

        import re

        return control.ss(*self.matrices(), self.period_s, inputs=["force_error_n"], outputs=["v_setpoint_mps"],
                          name=re.sub(r"[^A-Za-z0-9_]", "_", self.name))

    def conditioned_matrix(self) -> np.ndarray:
        """``A − L C``: the law's dynamics while a limit holds its output (empty gain: A)."""
        A, _B, C, _D = self.matrices()
        if not self.gain:
            return A
        return A - np.array(self.gain, dtype=float).reshape(-1, 1) @ C

    def dc_gain_mps_per_n(self) -> float:
        """``Y(1)``: steady velocity per newton of force error (inf for an integrating law)."""
        A, B, C, D = self.matrices()
        if self.n_states == 0:
            return float(D[0, 0])
        try:
            return float((C @ np.linalg.solve(np.eye(self.n_states) - A, B) + D)[0, 0])
        except np.linalg.LinAlgError:
            return math.inf

    def equivalent_damping_n_s_per_m(self) -> float:
        """``1 / Y(1)`` rounded to 12 significant digits: the damping an operator "feels" in steady motion.

        The rounding makes a law equal to the built-in admittance report
        exactly its ``D_d`` (``β/(1−α)`` is ``1/D_d`` only to a few ulps).
        """
        g = self.dc_gain_mps_per_n()
        if not (math.isfinite(g) and g > 0.0):
            return math.nan
        value = 1.0 / g
        return float(f"{value:.12g}")

    def to_json_dict(self) -> dict[str, Any]:
        return {"name": self.name, "period_s": self.period_s, "a": [list(r) for r in self.a], "b": list(self.b),
                "c": list(self.c), "d": self.d, "gain": list(self.gain), "conditioning": self.conditioning,
                "problems": list(self.problems)}

    @classmethod
    def from_statespace(cls, sys: Any, period_s: float, name: str = "law") -> LinearLaw:
        """Validate a user's ``control.StateSpace`` and derive its anti-windup conditioning.

        Raises
        ------
        UserError
            Not a ``StateSpace``, not SISO, wrong sampling time, non-finite
            matrices (one line naming ``name``).
        """
        import control

        if not isinstance(sys, control.StateSpace):
            hint = " (convert it with control.ss(...))" if isinstance(sys, control.TransferFunction) else ""
            raise UserError(f"{name}: returned {type(sys).__name__}, expected a discrete-time control.StateSpace{hint}")
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise UserError(f"{name}: not SISO ({sys.ninputs} inputs, {sys.noutputs} outputs): the law maps the "
                            "force error F_cmd − F_load (N) to the velocity setpoint (m/s)")
        dt = sys.dt
        if dt is None or dt is True or dt is False or not isinstance(dt, (int, float)) or dt == 0:
            raise UserError(f"{name}: dt = {dt!r}: the law must be discrete-time with dt = the control period "
                            f"{period_s} s (discretise with control.sample_system(sys, {period_s}))")
        if abs(float(dt) - period_s) > _DT_RTOL * period_s:
            raise UserError(f"{name}: dt = {dt} s: must equal the control period {period_s} s")
        A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (sys.A, sys.B, sys.C, sys.D))
        n = sys.nstates
        if n == 0:
            A, B, C = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0))
        for label, m in (("A", A), ("B", B), ("C", C), ("D", D)):
            if not np.all(np.isfinite(m)):
                raise UserError(f"{name}: matrix {label} has non-finite entries")
        gain, conditioning, problems = _conditioning(A, B, C, float(D[0, 0]))
        return cls(name=name, period_s=float(period_s), a=_mat(A) if n else (), b=tuple(float(v) for v in B.ravel()),
                   c=tuple(float(v) for v in C.ravel()), d=float(D[0, 0]), gain=gain, conditioning=conditioning,
                   problems=problems)


def _conditioning(A: np.ndarray, B: np.ndarray, C: np.ndarray, d: float
                  ) -> tuple[tuple[float, ...], str, tuple[str, ...]]:
    n = A.shape[0]
    if n == 0:
        return (), "none needed (static law)", ()
    if d != 0.0:
        L = B[:, 0] / d
        Ac = A - np.outer(L, C[0])
        rho = float(np.max(np.abs(np.linalg.eigvals(Ac))))
        problems: tuple[str, ...] = ()
        if not rho < 1.0:
            problems = (f"Hanus conditioning unstable: A − B·D⁻¹·C has spectral radius {rho:.4g} ≥ 1 (the law has a "
                        "zero on or outside the unit circle; a limited setpoint would make its state diverge)",)
        return tuple(float(v) for v in L), "hanus", problems
    # deadbeat observer gain by Ackermann's formula: L = A^n · O⁻¹ · e_n
    O = np.vstack([C @ np.linalg.matrix_power(A, i) for i in range(n)])
    if np.linalg.matrix_rank(O) < n or np.linalg.cond(O) > 1e12:
        return (), "none (unobservable)", (
            "D = 0 and (A, C) is not observable: the deadbeat conditioning cannot be built (reduce the law with "
            "control.minreal, or give it a direct feed-through D ≠ 0)",)
    e_n = np.zeros(n)
    e_n[-1] = 1.0
    L = np.linalg.matrix_power(A, n) @ np.linalg.solve(O, e_n)
    return tuple(float(v) for v in L), "deadbeat observer", ()


def builtin_law(params: AdmittanceParams, period_s: float) -> LinearLaw:
    """The built-in admittance as a :class:`LinearLaw` (states ``v`` and, with ``K_d > 0``, ``x_a``).

    ``v⁺ = α v + β (u − K_d x_a)``, ``x_a⁺ = x_a + T v⁺``, output ``v⁺``: the
    recursion of :class:`teleop.slave.admittance.Admittance` with its state
    written back from the commanded velocity (Hanus, ``L = B/D``).
    """
    from teleop.slave.admittance import discrete_coefficients

    alpha, beta = discrete_coefficients(params, period_s)
    k = params.stiffness_n_per_m
    T = period_s
    if k > 0.0:
        A = np.array([[alpha, -beta * k], [T * alpha, 1.0 - T * beta * k]])
        B = np.array([[beta], [T * beta]])
        C = np.array([[alpha, -beta * k]])
    else:
        A, B, C = np.array([[alpha]]), np.array([[beta]]), np.array([[alpha]])
    D = np.array([[beta]])
    # Hanus, L = B/D: with K_d > 0 the conditioned dynamics keep x_a's integrator of the commanded
    # velocity (a pole at 1, bounded by the travel): the built-in law's own, known behaviour, so no
    # "problem" is recorded for it (a user law with such a pole is refused instead)
    gain, conditioning, _problems = _conditioning(A, B, C, beta)
    return LinearLaw("built-in admittance", T, _mat(A), tuple(B.ravel().tolist()), tuple(C.ravel().tolist()), beta,
                     gain, conditioning)


class ConditionedLaw:
    """The running law: state and step (filterpy style over :class:`LinearLaw`), used by the slave core.

    Same protocol as :class:`teleop.slave.admittance.Admittance`:
    :meth:`free_velocity` (this period's output for the force error),
    :meth:`neutral_velocity` (the output with no force error),
    :meth:`commit` (the velocity actually commanded: conditions the state),
    :meth:`reset` (bumpless re-start at a tare). Pure Python on tuples: for
    the few states of an interaction law that is cheaper than numpy's
    per-call overhead.
    """

    __slots__ = ("law", "_n", "_c", "_d", "_ac", "_bc", "_gain", "_reset", "x", "_u")

    def __init__(self, law: LinearLaw) -> None:
        if law.problems or len(law.gain) != law.n_states:
            raise UserError(f"{law.name}: cannot run: {'; '.join(law.problems) or 'no conditioning gain'}")
        self.law = law
        n = law.n_states
        _A, B, _C, _D = law.matrices()
        L = np.array(law.gain, dtype=float).reshape(n, 1)
        Ac = law.conditioned_matrix()
        Bc = B - L * law.d
        self._n = n
        self._c = law.c
        self._d = law.d
        self._ac = _mat(Ac) if n else ()
        self._bc = tuple(float(v) for v in Bc.ravel())
        self._gain = law.gain
        # bumpless start: the state the conditioned law settles to with y_c = v and no input,
        # x = (I − A_c)⁻¹ L v (A_c is Schur: invertible)
        self._reset = tuple(float(v) for v in np.linalg.solve(np.eye(n) - Ac, L).ravel()) if n else ()
        self.x: list[float] = [0.0] * n
        self._u = 0.0

    def reset(self, v: float = 0.0) -> None:
        """New tare: the state of a law that has been commanding ``v`` with no force error."""
        self.x = [r * v for r in self._reset]

    def free_velocity(self, force_n: float) -> float:
        """``y = C x + D u`` for the force error ``u = F_cmd − F_load`` (N)."""
        self._u = force_n
        if self._n == 1:  # the common case, written out (same operation order as the loop below)
            return self._d * force_n + self._c[0] * self.x[0]
        y = self._d * force_n
        for ci, xi in zip(self._c, self.x):
            y += ci * xi
        return y

    def neutral_velocity(self) -> float:
        """The law's output with no force error (the operator is neutral)."""
        return self.free_velocity(0.0)

    def commit(self, v: float) -> None:
        """Condition the state on the commanded velocity ``v``: ``x⁺ = (A − LC) x + (B − LD) u + L v``."""
        x = self.x
        u = self._u
        if self._n == 1:
            x[0] = self._ac[0][0] * x[0] + self._bc[0] * u + self._gain[0] * v
            return
        new = []
        for row, b, g in zip(self._ac, self._bc, self._gain):
            acc = b * u + g * v
            for a, xj in zip(row, x):
                acc += a * xj
            new.append(acc)
        self.x = new


def parse_controller_spec(spec: str) -> tuple[Path, str]:
    """``FILE.py:NAME`` → (path, name); one-line UserError otherwise."""
    path_text, sep, name = spec.rpartition(":")
    if not sep or not path_text or not name:
        raise UserError(f"--controller {spec!r}: expected FILE.py:NAME")
    if not name.isidentifier():
        raise UserError(f"--controller {spec!r}: {name!r} is not a Python name")
    return Path(path_text), name


def load_controller(spec: str, period_s: float) -> LinearLaw:
    """Import ``FILE.py``, call ``NAME(period_s)`` and validate the returned law.

    Every failure is one line (:class:`UserError`, exit 2): missing file,
    a file that does not import, missing ``NAME``, ``NAME`` not callable or
    raising, wrong return type, not SISO, wrong ``dt``, non-finite matrices.
    """
    import importlib.util
    import sys
    import warnings

    path, name = parse_controller_spec(spec)
    if not path.is_file():
        raise UserError(f"--controller {spec}: no such file {path}")
    mod_name = f"_fracture_teleop_controller_{abs(hash(str(path.resolve())))}"
    loader_spec = importlib.util.spec_from_file_location(mod_name, path)
    if loader_spec is None or loader_spec.loader is None:
        raise UserError(f"--controller {spec}: {path} is not a Python file")
    module = importlib.util.module_from_spec(loader_spec)
    sys.modules[mod_name] = module  # dataclasses and pickling in the user's file look their module up here
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loader_spec.loader.exec_module(module)
    except Exception as exc:  # noqa: BLE001 - anything the user's file raises is their error, one line
        sys.modules.pop(mod_name, None)
        raise UserError(f"--controller {spec}: importing {path} failed: {type(exc).__name__}: {exc}") from None
    factory = getattr(module, name, None)
    if factory is None:
        raise UserError(f"--controller {spec}: {path} defines no {name!r}")
    if not callable(factory):
        raise UserError(f"--controller {spec}: {name} is not callable (expected {name}(period_s) -> StateSpace)")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sys = factory(period_s)
    except Exception as exc:  # noqa: BLE001
        raise UserError(f"--controller {spec}: {name}({period_s}) raised {type(exc).__name__}: {exc}") from None
    try:
        return LinearLaw.from_statespace(sys, period_s, name=f"{path.name}:{name}")
    except UserError as exc:
        raise UserError(f"--controller {spec}: {str(exc).split(': ', 1)[-1]}") from None


def operator_damping(config: SlaveConfig, law: LinearLaw | None = None) -> float:
    """The damping the scripted operator has learned to push against (N·s/m).

    The built-in admittance's ``D_d``; with a user's law, the damping it
    presents in steady motion (``1/Y(1)``), or ``D_d`` if it has none (an
    integrating law).
    """
    if law is not None:
        d = float(law.equivalent_damping_n_s_per_m())
        if math.isfinite(d) and d > 0.0:
            return d
    return config.admittance.damping_n_s_per_m
