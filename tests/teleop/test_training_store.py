"""The training database: versioned schema, atomic writes, one-line errors; curriculum and cases."""

from __future__ import annotations

import sqlite3
import threading
from pathlib import Path

import pytest

from sim_plant import scenarios
from sim_plant.cases import CASES, get_case
from teleop.cli import main
from teleop.core.errors import UserError
from teleop.training.progress import next_case, report
from teleop.training.store import MIGRATIONS, SCHEMA_VERSION, StoreError, TrainingStore, default_db_path

# on the wall clock in this process (threads, sockets, timeouts): with the process tests, one at a time
# and at normal priority under two xdist workers (tests/conftest.py)
pytestmark = pytest.mark.wallclock


def _result(score: float) -> dict:
    return {"score": score, "components": {"peak_contact_force_n": {"value": 1.0, "points": 20.0, "weight": 25.0}},
            "weakest": "peak_contact_force_n", "disturbed": False, "scoring_version": 1}


def _add(store: TrainingStore, trainee: str, scenario: str, score: float) -> int:
    return store.add_attempt(trainee, _result(score), scenario=scenario, started_utc="2026-12-15T17:00:00.000Z",
                             device="virtual", operator="steady", seed=0, recording="/r/session.tlog")


def test_new_file_gets_the_current_schema_and_keeps_attempts_in_order(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "t.sqlite"
    with TrainingStore.open(path) as store:
        assert store.schema_version == SCHEMA_VERSION
        ids = [_add(store, "ann", "first-reduction", s) for s in (60.0, 80.5, 70.0)]
        _add(store, "bob", "light-tissue", 90.0)
    with TrainingStore.open(path) as store:
        got = store.attempts("ann")
        assert [a.id for a in got] == ids and [a.score for a in got] == [60.0, 80.5, 70.0]
        assert store.best_scores("ann") == {"first-reduction": 80.5}
        assert store.trainees() == ["ann", "bob"]
    raw = sqlite3.connect(path)  # a real SQLite file, read without the project's code
    assert raw.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert raw.execute("SELECT count(*) FROM attempts").fetchone()[0] == 4
    raw.close()


def test_an_old_file_is_upgraded_in_place(tmp_path: Path) -> None:
    path = tmp_path / "v1.sqlite"
    db = sqlite3.connect(path, isolation_level=None)
    MIGRATIONS[0](db)
    db.execute("PRAGMA user_version = 1")
    db.execute("INSERT INTO trainees(name, created_utc) VALUES ('ann', 'then')")
    db.execute("INSERT INTO attempts(trainee_id, scenario, started_utc, device, operator, seed, score, components,"
               " recording) VALUES (1, 'first-reduction', 'then', 'virtual', 'steady', 0, 55.5, '{}', 'x.tlog')")
    db.close()
    with TrainingStore.open(path) as store:
        assert store.schema_version == SCHEMA_VERSION
        (a,) = store.attempts("ann")
        assert a.score == 55.5 and a.scoring_version == 1 and not a.disturbed


def test_a_newer_or_foreign_file_is_refused_untouched(tmp_path: Path) -> None:
    newer = tmp_path / "newer.sqlite"
    db = sqlite3.connect(newer)
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    db.close()
    with pytest.raises(StoreError, match="newer"):
        TrainingStore.open(newer)
    foreign = tmp_path / "foreign.sqlite"
    db = sqlite3.connect(foreign)
    db.execute("CREATE TABLE t (x)")
    db.close()
    with pytest.raises(StoreError, match="not a fracture-teleop training file"):
        TrainingStore.open(foreign)


def test_corrupt_file_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.sqlite"
    bad.write_bytes(b"this is not SQLite" * 100)
    with pytest.raises(StoreError, match="damaged"):
        TrainingStore.open(bad)
    assert main(["train", "--trainee", "ann", "--db", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "damaged" in err[0]
    assert bad.read_bytes() == b"this is not SQLite" * 100  # never "repaired" over the user's data


def test_a_locked_database_fails_after_the_timeout(tmp_path: Path) -> None:
    path = tmp_path / "t.sqlite"
    TrainingStore.open(path).close()
    store = TrainingStore.open(path, timeout_s=0.2)
    holder = sqlite3.connect(path, isolation_level=None)
    holder.execute("BEGIN EXCLUSIVE")
    try:
        with pytest.raises(StoreError, match="locked"):  # opening reads the schema: locked out too
            TrainingStore.open(path, timeout_s=0.2)
        with pytest.raises(StoreError, match="locked"):
            _add(store, "ann", "first-reduction", 50.0)
    finally:
        store.close()
        holder.execute("ROLLBACK")
        holder.close()


def test_a_failed_write_leaves_nothing_half_done(tmp_path: Path) -> None:
    path = tmp_path / "t.sqlite"
    with TrainingStore.open(path) as store:
        bad = {**_result(50.0), "not_json": object()}
        with pytest.raises(TypeError):
            store.add_attempt("ann", bad, scenario="x", started_utc="t", device="virtual", operator=None, seed=0,
                              recording="r")
        assert store.trainees() == []  # the trainee row of the failed attempt was rolled back too
        with pytest.raises(StoreError, match="score"):
            store.add_attempt("ann", _result(120.0), scenario="x", started_utc="t", device="virtual",
                              operator=None, seed=0, recording="r")


def test_concurrent_writers_all_land(tmp_path: Path) -> None:
    path = tmp_path / "t.sqlite"
    TrainingStore.open(path).close()
    errors: list[BaseException] = []

    def write(i: int) -> None:
        try:
            with TrainingStore.open(path, timeout_s=10.0) as store:
                for k in range(5):
                    _add(store, f"t{i}", "first-reduction", float(10 * i + k))
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    with TrainingStore.open(path) as store:
        assert sum(len(store.attempts(f"t{i}")) for i in range(4)) == 20


def test_default_path_follows_xdg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    assert default_db_path() == tmp_path / "fracture-teleop" / "training.sqlite"


def test_curriculum_advances_past_passed_cases() -> None:
    first, second, third = CASES[0].name, CASES[1].name, CASES[2].name
    assert next_case({}, 75.0).name == first
    assert next_case({first: 74.9}, 75.0).name == first
    assert next_case({first: 80.0}, 75.0).name == second
    assert next_case({first: 80.0, second: 90.0}, 75.0).name == third
    everything = {c.name: 90.0 for c in CASES} | {CASES[4].name: 76.0}
    assert next_case(everything, 75.0).name == CASES[4].name  # all passed: practise the weakest


def test_report_orders_attempts_and_picks_the_best(tmp_path: Path) -> None:
    with TrainingStore.open(tmp_path / "t.sqlite") as store:
        for s in (40.0, 90.0, 60.0):
            _add(store, "ann", CASES[0].name, s)
        rep = report("ann", store.attempts("ann"), 75.0)
    assert [a["score"] for a in rep["attempts"]] == [40.0, 90.0, 60.0]
    assert rep["best"][CASES[0].name]["score"] == 90.0 and rep["next_scenario"] == CASES[1].name


def test_case_library_spans_the_factors_and_hides_the_bone() -> None:
    assert len(CASES) >= 6
    masses = {c.tissue_mass_g for c in CASES}
    assert min(masses) == 6 and max(masses) == 36
    assert len({c.collision_angle_deg for c in CASES}) > 1 and len({c.collision_area_mm2 for c in CASES}) > 1
    assert len({c.gap_mm for c in CASES}) > 2 and any(c.sensor_noise_std_n > 0.003 for c in CASES)
    assert any(c.tension_scale < 1 for c in CASES) and any(c.contact_stiffness_scale > 1 for c in CASES)
    assert {c.difficulty for c in CASES} == {1, 2, 3, 4, 5}
    for c in CASES:
        assert set(c.public()) == {"name", "description", "difficulty"}
        assert "mm" not in c.description.replace("mm²", "")  # no distance in what the trainee reads
        p = scenarios.rig_params(c.name)  # sim-plant --scenario serves the same rig
        assert p == c.rig_params()
        gaps = [c.gap_for(s) for s in range(20)]
        assert all(abs(g / c.gap_mm - 1.0) <= c.gap_jitter + 1e-12 for g in gaps) and len(set(gaps)) > 1
    assert get_case("slack-tissue").rig_params().tissue.initial_tension_n < 0.2
    with pytest.raises(UserError, match="first-reduction"):
        get_case("nope")


def test_cli_refuses_bad_input_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = str(tmp_path / "t.sqlite")
    for argv, text in (
        (["train"], "--trainee"),
        (["train", "--trainee", "", "--db", db], "printable"),
        (["train", "--trainee", "a", "--db", db, "--scenario", "nope"], "unknown training scenario"),
        (["train", "--trainee", "a", "--db", db, "--seed", "-1"], "--seed"),
        (["train", "--trainee", "a", "--db", db, "--plot", "x.png"], "--report"),
        (["train", "--report", "--trainee", "a", "--db", str(tmp_path / "none.sqlite")], "no such file"),
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and text in err[0], (argv, err)


def test_truth_and_command_recordings_never_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    old = tmp_path / "truth.csv"
    old.write_text("earlier\n")
    assert main(["sim-plant", "--listen", "udp:127.0.0.1:0", "--truth", str(old), "--duration", "0.1"]) == 2
    assert "already exists" in capsys.readouterr().err and old.read_text() == "earlier\n"
