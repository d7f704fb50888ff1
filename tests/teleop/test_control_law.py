"""Your own control law in the loop (issue 16): loading, conditioning (anti-windup), proof, equality with the built-in."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst

from plant.description import REFERENCE_RIG
from teleop.core.errors import StabilityError, UserError
from teleop.slave import stability as st
from teleop.slave.admittance import Admittance
from teleop.slave.config import AdmittanceParams, SlaveConfig
from teleop.slave.control_law import ConditionedLaw, LinearLaw, builtin_law, load_controller

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
CONTROLLERS = EXAMPLES / "controllers.py"
T = SlaveConfig().control_period_s


def _law(name: str) -> LinearLaw:
    return load_controller(f"{CONTROLLERS}:{name}", T)


# ---------------------------------------------------------------- loading: one line, exit 2


def _write(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "my_law.py"
    p.write_text("import control\nimport numpy as np\n" + body, encoding="utf-8")
    return p


@pytest.mark.parametrize(("body", "name", "message"), [
    ("", "law", "defines no 'law'"),
    ("law = 3\n", "law", "not callable"),
    ("def law(T):\n    raise RuntimeError('boom')\n", "law", "raised RuntimeError: boom"),
    ("def law(T):\n    return control.tf([1], [1, 1], T)\n", "law", "returned TransferFunction"),
    ("def law(T):\n    return 2.0\n", "law", "returned float"),
    ("def law(T):\n    return control.ss(np.eye(2) * 0.5, np.eye(2), np.eye(2), np.zeros((2, 2)), T)\n", "law",
     r"not SISO \(2 inputs, 2 outputs\)"),
    ("def law(T):\n    return control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])\n", "law", "dt = 0"),
    ("def law(T):\n    return control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], True)\n", "law", "dt = True"),
    ("def law(T):\n    return control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 2 * T)\n", "law",
     "must equal the control period"),
    ("def law(T):\n    return control.ss([[float('nan')]], [[1.0]], [[1.0]], [[0.0]], T)\n", "law",
     "matrix A has non-finite entries"),
    ("import no_such_module_xyz\n", "law", "importing"),
])
def test_bad_user_files_are_one_line_errors(tmp_path, body, name, message) -> None:
    p = _write(tmp_path, body)
    with pytest.raises(UserError, match=message) as info:
        load_controller(f"{p}:{name}", T)
    assert "\n" not in str(info.value) and not isinstance(info.value, StabilityError)


@pytest.mark.parametrize(("spec", "message"), [
    ("nowhere.py:law", "no such file"),
    ("examples/controllers.py", "expected FILE.py:NAME"),
    ("examples/controllers.py:not-a-name", "not a Python name"),
])
def test_bad_specs_are_one_line_errors(spec, message) -> None:
    with pytest.raises(UserError, match=message):
        load_controller(spec, T)


def test_cli_reports_a_bad_controller_in_one_line_with_exit_2(tmp_path, capsys) -> None:
    from teleop.cli import main

    p = _write(tmp_path, "def law(T):\n    return control.tf([1], [1, 1], T)\n")
    for cmd in (["stability"], ["simulate", "--experiment", "4.5"],
                ["slave", "--plant", "udp:127.0.0.1:9", "--operator", "steady"]):
        assert main([*cmd, "--controller", f"{p}:law"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "returned TransferFunction" in err, err


# ---------------------------------------------------------------- the conditioned law


def test_builtin_law_as_data_is_the_built_in_recursion() -> None:
    law = builtin_law(AdmittanceParams(), T)
    assert law.conditioning == "hanus" and law.gain == (1.0,) and not law.problems
    user = _law("builtin_equivalent")
    assert (user.a, user.b, user.c, user.d, user.gain) == (law.a, law.b, law.c, law.d, law.gain)
    assert user.equivalent_damping_n_s_per_m() == 2000.0


@settings(max_examples=60, deadline=None)
@given(hst.lists(hst.tuples(hst.floats(-40.0, 40.0), hst.floats(0.0, 1.0), hst.sampled_from(["run", "neutral",
                                                                                                 "reset"])),
                 min_size=1, max_size=300))
def test_built_in_equivalent_law_is_bit_identical_to_the_admittance(steps) -> None:
    """Every period: same free velocity, for any force, any limiting of the setpoint, neutral and tare resets."""
    adm = Admittance(AdmittanceParams(), T)
    law = ConditionedLaw(_law("builtin_equivalent"))
    v_prev = 0.0
    for force, limit, kind in steps:
        if kind == "reset":
            adm.reset(v_prev)
            law.reset(v_prev)
        if kind == "neutral":
            a, b = adm.neutral_velocity(), law.neutral_velocity()
        else:
            a, b = adm.free_velocity(force), law.free_velocity(force)
        assert a == b
        v = a * limit  # a limiter scaled it back (any sector [0, 1] stage)
        adm.commit(v)
        law.commit(v)
        v_prev = v


@settings(max_examples=40, deadline=None)
@given(hst.lists(hst.tuples(hst.floats(-30.0, 30.0), hst.floats(-0.02, 0.02)), min_size=2, max_size=50),
       hst.floats(-30.0, 30.0))
def test_hanus_state_depends_only_on_what_was_commanded(history, other_force) -> None:
    """D ≠ 0: after a commit the state does not depend on this period's force (x⁺ = (A−BD⁻¹C)x + BD⁻¹y_c)."""
    law_data = _law("dual_damping")
    a, b = ConditionedLaw(law_data), ConditionedLaw(law_data)
    for force, commanded in history:
        a.free_velocity(force)
        b.free_velocity(force)
        a.commit(commanded)
        b.commit(commanded)
    a.free_velocity(history[-1][0])
    b.free_velocity(other_force)
    a.commit(0.001)
    b.commit(0.001)
    assert np.allclose(a.x, b.x, rtol=1e-9, atol=1e-15)


def test_deadbeat_conditioning_forgets_the_initial_state_in_n_periods() -> None:
    """D = 0: after n limited periods the state is fixed by the last n inputs and commanded outputs."""
    law_data = _law("delayed_damper")
    assert law_data.conditioning == "deadbeat observer" and law_data.d == 0.0
    rng = np.random.default_rng(1)
    a, b = ConditionedLaw(law_data), ConditionedLaw(law_data)
    a.x = [0.3]
    b.x = [-5.0]
    for _ in range(law_data.n_states):
        force, commanded = rng.uniform(-20, 20), rng.uniform(-0.01, 0.01)
        a.free_velocity(force)
        b.free_velocity(force)
        a.commit(commanded)
        b.commit(commanded)
    assert a.x == pytest.approx(b.x, abs=1e-15)
    # and it is the built-in recursion delayed by one period: x⁺ = α·y_c + β·u
    alpha, beta = math.exp(-2000.0 * T / 3.0), (1.0 - math.exp(-2000.0 * T / 3.0)) / 2000.0
    a.free_velocity(7.0)
    a.commit(0.004)
    assert a.x[0] == pytest.approx(alpha * 0.004 + beta * 7.0, rel=1e-12)


@pytest.mark.parametrize("name", ["builtin_equivalent", "dual_damping", "delayed_damper"])
def test_conditioned_law_cannot_wind_up(name) -> None:
    """A long push against a closed limit (setpoint held at 0): the state stays at what was commanded,
    and on release the law restarts from there — not from seconds of integrated force."""
    data = _law(name)
    law = ConditionedLaw(data)
    for _ in range(20000):  # 20 s at 25 N with the setpoint clamped to 0
        law.free_velocity(25.0)
        law.commit(0.0)
    y = law.free_velocity(25.0)
    # a fresh law clamped for only n periods gives the same output: the 20 s are forgotten
    fresh = ConditionedLaw(data)
    for _ in range(max(1, data.n_states)):
        fresh.free_velocity(25.0)
        fresh.commit(0.0)
    assert y == pytest.approx(fresh.free_velocity(25.0), rel=1e-6, abs=1e-12)
    # the unconditioned law would sit at full speed 25 N / 2000 N·s/m and lunge forward on release
    assert y < 0.6 * 25.0 / 2000.0


def test_without_limits_the_conditioned_law_is_the_law() -> None:
    """Nothing limits (y_c = y): the running law equals the user's model, python-control's forced_response."""
    import control

    data = _law("dual_damping")
    law = ConditionedLaw(data)
    u = np.sin(np.arange(500) * 0.05) * 10.0
    ys = []
    for uk in u:
        y = law.free_velocity(float(uk))
        law.commit(y)
        ys.append(y)
    ref = control.forced_response(data.statespace(), T=np.arange(500) * T, U=u).outputs
    assert np.allclose(ys, np.ravel(ref), rtol=1e-9, atol=1e-15)


# ---------------------------------------------------------------- the proof with a user law


@pytest.fixture(scope="module")
def proofs() -> dict[str, st.StabilityReport]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # memoised in this process: the CLI tests (test_workbench_cli) reuse them
        return {name: st.prove(SlaveConfig(), law=_law(name), file_cache=False)
                for name in ("builtin_equivalent", "underdamped", "dual_damping", "delayed_damper")}


def test_proof_of_the_built_in_equivalent_law_equals_the_built_in_proof(proofs) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        builtin = st.prove(SlaveConfig(), file_cache=False)
    user = proofs["builtin_equivalent"]
    assert user.ok and builtin.ok
    for a, b in zip(builtin.cases, user.cases):
        assert a.environment == b.environment and a.latency_s == b.latency_s
        assert a.spectral_radius == pytest.approx(b.spectral_radius, abs=1e-12)
        assert a.gain_margin_db == pytest.approx(b.gain_margin_db, rel=1e-9)
        assert a.phase_margin_deg == pytest.approx(b.phase_margin_deg, rel=1e-9)
    assert user.passivity_min_re == pytest.approx(builtin.passivity_min_re, rel=1e-9)


def test_far_too_little_damping_is_refused_naming_the_case(proofs) -> None:
    bad = proofs["underdamped"]
    assert not bad.ok
    assert bad.reason.startswith("contact 126300 N/m at latency") and "spectral radius" in bad.reason
    assert bad.worst_case.environment == "contact 126300 N/m" and not bad.worst_case.ok


def test_own_law_with_more_contact_damping_has_more_gain_margin(proofs) -> None:
    good = proofs["dual_damping"]
    assert good.ok and good.worst_gain_margin_db > proofs["builtin_equivalent"].worst_gain_margin_db + 3.0


def test_a_one_period_delay_costs_passivity(proofs) -> None:
    """Y(z) = β/(z − α): at the Nyquist frequency Re Y < 0 — refused although every loop has margins."""
    r = proofs["delayed_damper"]
    assert all(c.ok for c in r.cases) and r.passivity_min_re < 0.0
    assert not r.ok and "not passive" in r.reason


def test_structural_problems_of_a_law_are_refused() -> None:
    import control

    integrator = LinearLaw.from_statespace(control.ss([[1.0]], [[T]], [[1.0]], [[1e-4]], T), T, "integrator")
    assert any("do not decay" in p for p in st.law_problems(integrator))
    nmp = LinearLaw.from_statespace(control.ss([[0.5]], [[1.0]], [[-3.0]], [[1.0]], T), T, "nmp")  # zero at 3.5
    assert nmp.problems and "Hanus conditioning unstable" in nmp.problems[0]
    unobs = LinearLaw.from_statespace(control.ss([[0.5, 0.0], [0.0, 0.2]], [[1.0], [1.0]], [[1.0, 0.0]], [[0.0]], T),
                                      T, "unobservable")
    assert unobs.problems and "not observable" in unobs.problems[0]
    with pytest.raises(UserError, match="cannot run"):
        ConditionedLaw(nmp)
    with pytest.raises(StabilityError, match="control law nmp outside the proven stable region: Hanus"):
        st.require_stable(SlaveConfig(), law=nmp)


def test_require_stable_caches_per_law(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    key = st._cache_key(SlaveConfig(), REFERENCE_RIG, None, _law("underdamped"))
    st._CACHE.pop(key, None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(StabilityError) as info:
            st.require_stable(SlaveConfig(), law=_law("underdamped"))
        assert info.value.exit_status == 3 and "\n" not in str(info.value)
        st._CACHE.pop(key)  # the file cache answers now, with the same verdict
        with pytest.raises(StabilityError):
            st.require_stable(SlaveConfig(), law=_law("underdamped"))
    assert len(list((tmp_path / "fracture-teleop").glob("stability-*.json"))) == 1


# ---------------------------------------------------------------- in the slave core: safety stages unchanged


def _records(run) -> list:  # type: ignore[no-untyped-def]
    from teleop.protocol.messages import SafetyState
    from teleop.slave.invariants import PeriodRecord

    tr = run.trace
    return [PeriodRecord(t, SafetyState(int(s)), None, v, force_n=f, pos_m=p)
            for t, s, v, f, p in zip(tr["t_s"], tr["state"], tr["v_setpoint_mps"], tr["fz_true_n"], tr["pos_m"])]


@pytest.mark.parametrize(("name", "injected"), [
    ("dual_damping", False), ("underdamped", False), ("delayed_damper", False),
    # (HOLD whose cause has cleared let +x through before safety-core's hold_bounds fix: this case found it too)
    ("dual_damping", True),
])
def test_every_safety_stage_after_a_user_law_still_holds(name, injected) -> None:
    """The independent invariant monitor over whole traces: stop bounds, decel ramps, hold travel, force limit —
    also for laws the proof refuses (run here without it); the clamp, and a heartbeat lost mid-push."""
    from teleop.studies.lockstep import Injection, SessionSpec, run_session
    from teleop.slave.invariants import MonitorLimits, check_trace

    cfg = SlaveConfig()
    limits = MonitorLimits.from_config(cfg, check_resume=False)  # the trace does not carry the deadman
    for injections in ((Injection("heartbeat_loss", 0.15, 0.1),),) if injected else ((),):
        run = run_session(SessionSpec(experiment="4.5", controller=_law(name), record=True, injections=injections,
                                      max_duration_s=8.0))
        assert run.trace is not None
        v = np.asarray(run.trace["v_setpoint_mps"])
        assert np.max(np.abs(v)) <= cfg.limits.max_speed_mps + 1e-12
        step = np.abs(np.diff(v))
        assert np.max(step) <= max(cfg.limits.max_accel_mps2, cfg.limits.max_decel_mps2) * cfg.control_period_s + 1e-12
        violations = check_trace(_records(run), limits)
        assert not violations, [str(x) for x in violations[:5]]
        if not injections and name != "underdamped":
            # (with the underdamped law, refused by the proof, the setpoint reverses several times after
            # contact and the detector does not fire within 8 s — the invariants above still hold)
            assert run.detected and run.final_state == "COLLISION_CLAMPED"


@settings(max_examples=25, deadline=None)
@given(hst.lists(hst.tuples(hst.floats(-25.0, 25.0), hst.booleans(), hst.floats(-8.0, 8.0)), min_size=5,
                 max_size=40))
def test_core_with_the_built_in_equivalent_law_is_the_built_in_core(segments) -> None:
    """Generated operator/force sequences (deadman edges, neutral, pushes, force ramps): every output equal."""
    from plant.interface import AxisMode, AxisState, ForceSample, Received
    from teleop.protocol.messages import Heartbeat, OperatorCommand
    from teleop.slave.core import SlaveCore

    cfg = SlaveConfig()
    a, b = SlaveCore(cfg, detector=None), SlaveCore(cfg, detector=None, law=_law("builtin_equivalent"))
    T = cfg.control_period_s
    pos, seq, k, force = 0.0, 0, 0, 3.0
    for f_cmd, deadman, slope in segments:
        for _ in range(25):
            k += 1
            t = k * T
            tel = [Received(t, AxisState(t, pos, 0.0, 0.0, AxisMode.VELOCITY))]
            if k % 10 == 0:
                seq += 1
                force += slope * 0.01
                tel.append(Received(t, ForceSample(t - 0.002, force, seq)))
            cmd, hb = OperatorCommand(t, k, f_cmd, deadman), Heartbeat(t, k, "m")
            out_a, out_b = a.step(t, cmd, hb, tel), b.step(t, cmd, hb, tel)
            assert out_a.command == out_b.command
            if out_a.command.mode == AxisMode.VELOCITY:
                pos += out_a.command.setpoint * T


def test_virtual_spring_configuration_is_proven_its_conserved_offset_set_aside() -> None:
    """K_d > 0: x_a and the drive's x_ref integrate the same velocity — one simple eigenvalue at z = 1
    (their offset), set aside; every other mode inside the unit circle and the margins as required."""


    cfg = SlaveConfig(admittance=AdmittanceParams(stiffness_n_per_m=500.0))
    env = st.environments(REFERENCE_RIG.environment.contact_stiffness_max_n_per_m)[-1]
    L = st.lifted_loop(cfg, REFERENCE_RIG.drive, env, cfg.sensor_latency_max_s)
    lam = np.linalg.eigvals(np.asarray(L.A) - np.asarray(L.B) @ np.asarray(L.C))
    assert np.sum(np.abs(lam - 1.0) < 1e-9) == 1  # exactly one, simple
    assert st.closed_loop_spectral_radius(L) < 0.99
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        report = st.check_stability(cfg)
    assert report.ok, report.reason
