"""The SQLite store: exact round trips, crash safety, threads, isolation, PINs, hostile input."""

from __future__ import annotations

import json
import multiprocessing
import os
import random
import signal
import sqlite3
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import casl
from casl.core.errors import (
    InvalidConfig,
    InvalidDemonstration,
    InvalidProfileName,
    PinRequired,
    ProfileExists,
    ProfileLocked,
    ProfileNotFound,
    RunNotFound,
    SessionNotFound,
    StorageError,
    WrongPin,
)
from casl.storage import LOCKOUT_SECONDS, MAX_PIN_ATTEMPTS, Store, default_db_path


class FakeClock:
    def __init__(self, t: float = 1_800_000_000.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def store(tmp_path: Path, clock: FakeClock):
    with Store(tmp_path / "casl.db", clock=clock) as s:
        yield s


def arrays(
    rng: np.random.Generator, k: int = 50, n: int = 3, m: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    return rng.normal(size=(k, n)), rng.normal(size=(k, m))


def dump(path: Path) -> list[str]:
    """Every row of the file, to show that a refused operation changed nothing."""
    conn = sqlite3.connect(path)
    try:
        return list(conn.iterdump())
    finally:
        conn.close()


# --- schema and connections -------------------------------------------------------------------


def test_connection_uses_wal_foreign_keys_full_sync_and_busy_timeout(store: Store):
    db = store._db()
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert db.execute("PRAGMA foreign_keys").fetchone()[0] == 1
    assert db.execute("PRAGMA synchronous").fetchone()[0] == 2
    assert db.execute("PRAGMA busy_timeout").fetchone()[0] == 30_000
    assert {
        "profiles",
        "sessions",
        "demonstrations",
        "samples",
        "models",
        "ranking_history",
        "imports",
    } <= set(db.table_names())


def test_power_safe_off_trades_the_fsync_for_normal_sync(tmp_path: Path):
    with Store(tmp_path / "n.db", power_safe=False) as s:
        assert s._db().execute("PRAGMA synchronous").fetchone()[0] == 1


def test_reopening_applies_no_migration_twice(tmp_path: Path):
    Store(tmp_path / "a.db").close()
    with Store(tmp_path / "a.db") as again:
        rows = list(again._db().query("SELECT name FROM _sqlite_migrations"))
    assert [r["name"] for r in rows] == [
        "m001_initial",
        "m002_model_world",
        "m003_history_of_deletions",
        "m004_timed_out_runs",
    ]


def test_default_db_path_honours_casl_db_then_xdg(monkeypatch: pytest.MonkeyPatch, tmp_path: Path):
    monkeypatch.setenv("CASL_DB", str(tmp_path / "x.db"))
    assert default_db_path() == tmp_path / "x.db"
    monkeypatch.delenv("CASL_DB")
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    assert default_db_path() == tmp_path / "data" / "casl" / "casl.db"


def test_a_file_that_is_not_a_database_is_one_clear_error(tmp_path: Path):
    (tmp_path / "junk.db").write_bytes(b"this is not SQLite" * 100)
    with pytest.raises(StorageError, match=r"junk\.db.*file is not a database"):
        Store(tmp_path / "junk.db")


def test_memory_database_is_refused_because_threads_would_not_share_it():
    with pytest.raises(InvalidConfig):
        Store(":memory:")


# --- exact round trips ------------------------------------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def sample_pairs(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    k = draw(st.integers(2, 40))
    n, m = draw(st.sampled_from([(2, 2), (3, 2)]))
    states = np.array(draw(st.lists(finite, min_size=k * n, max_size=k * n))).reshape(k, n)
    controls = np.array(draw(st.lists(finite, min_size=k * m, max_size=k * m))).reshape(k, m)
    return states, controls


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(pair=sample_pairs())
def test_samples_round_trip_bit_for_bit(store: Store, pair: tuple[np.ndarray, np.ndarray]):
    profile = store.open_profile(store.create_profile(f"p{len(store.list_profiles())}").name)
    states, controls = pair
    run = profile.add_run(pair, outcome="goal", dt=0.05)
    got_states, got_controls = profile.samples(run.id)
    assert got_states.tobytes() == states.tobytes()  # -0.0, subnormals and 1e308 included
    assert got_controls.tobytes() == controls.tobytes()
    demo = profile.dataset().demonstrations[0]
    assert demo.states.tobytes() == states.tobytes()


tokens = st.text(alphabet="abcxyz019_.-", min_size=1, max_size=12)
json_values = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**70), 2**70), finite, st.text(max_size=8)
)


@st.composite
def datasets(draw: st.DrawFn) -> casl.Dataset:
    demos = []
    for j in range(draw(st.integers(1, 4))):
        label = draw(st.sampled_from(["safe", "semisafe", "failure"]))
        base = {"failure": -0.5, "semisafe": 0.0, "safe": 0.5}[label]
        reward = base + draw(st.floats(0, 0.49)) * (-1 if label == "failure" else 1)
        states, controls = draw(sample_pairs().filter(lambda p: p[0].shape[1] == 3))
        fields = {
            "id": f"d{j}-" + draw(tokens),
            "label": label,
            "reward": reward,
            "states": states,
            "controls": controls,
            "dt": draw(st.one_of(st.none(), st.floats(1e-4, 10))),
            "rank": draw(st.one_of(st.none(), st.integers(-(2**63) + 1, 2**63 - 1))),
            "outcome": draw(
                st.one_of(st.none(), st.text(min_size=1, max_size=20).filter(str.isprintable))
            ),
            "metadata": draw(st.dictionaries(st.text(max_size=5), json_values, max_size=3)),
        }
        if draw(st.booleans()):
            fields.update(world=draw(tokens), clearance=draw(finite), assist=draw(st.booleans()))
        demos.append(casl.Demonstration(**fields))
    return casl.Dataset(dynamics="unicycle", dt=draw(st.floats(1e-3, 1)), demonstrations=demos)


def same_data(a: casl.Dataset, b: casl.Dataset) -> None:
    assert (a.dynamics, a.dynamics_params) == (b.dynamics, b.dynamics_params)
    assert len(a.demonstrations) == len(b.demonstrations)
    for x, y in zip(a.demonstrations, b.demonstrations, strict=True):
        assert (x.id, x.label, x.reward, x.rank, x.outcome, x.metadata) == (
            y.id,
            y.label,
            y.reward,
            y.rank,
            y.outcome,
            y.metadata,
        )
        assert x.states.tobytes() == y.states.tobytes()
        assert x.controls.tobytes() == y.controls.tobytes()
        assert a.dt_of(x) == b.dt_of(y)
        extra = dict(x.model_extra or {})
        assert extra.pop("number") >= 1  # the app's run number, added on the way out
        assert extra == {k: v for k, v in (y.model_extra or {}).items() if k != "number"}


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(dataset=datasets())
def test_import_then_export_gives_the_same_data(store: Store, dataset: casl.Dataset):
    profile = store.open_profile(store.create_profile(f"p{len(store.list_profiles())}").name)
    profile.import_dataset(dataset)
    exported = profile.export_dataset()
    same_data(exported, dataset)
    same_data(casl.Dataset.from_json_dict(json.loads(json.dumps(exported.to_json_dict()))), dataset)


def test_paper_dataset_file_round_trips_exactly(
    store: Store, paper_data: casl.Dataset, tmp_path: Path
):
    profile = store.open_profile(store.create_profile("paper").name)
    profile.import_dataset(paper_data)
    profile.export_dataset(tmp_path / "out.json")
    out = json.loads((tmp_path / "out.json").read_text())
    numbers = [d.pop("number") for d in out["demonstrations"]]  # the app's "Run 1", ...
    assert numbers == list(range(1, len(paper_data.demonstrations) + 1))
    assert out == json.loads(json.dumps(paper_data.to_json_dict()))


# --- crashes ----------------------------------------------------------------------------------

RUNS_PER_IMPORT = 25


def _import_until_killed(path: str, base: list[casl.Demonstration], tag: str, pipe) -> None:
    profile = Store(path).open_profile("writer")
    pipe.send("ready")
    for batch in range(10**6):
        demos = [d.model_copy(update={"id": f"{tag}.{batch}.{j}"}) for j, d in enumerate(base)]
        dataset = casl.Dataset.model_construct(
            dynamics="unicycle",
            dynamics_params={},
            dt=0.05,
            demonstrations=demos,
            format="casl.dataset/v1",
        )
        pipe.send(("begin", batch))
        profile.import_dataset(dataset, source=f"{tag}.{batch}")
        pipe.send(("commit", batch))


def test_sigkill_during_imports_leaves_each_import_whole_or_absent(
    tmp_path: Path, rng: np.random.Generator
):
    path = str(tmp_path / "killed.db")
    with Store(path) as s:
        s.create_profile("writer")
    base = [
        casl.Demonstration(
            id=str(j),
            label="safe",
            reward=1.0,
            states=rng.normal(size=(400, 3)),
            controls=rng.normal(size=(400, 2)),
        )
        for j in range(RUNS_PER_IMPORT)
    ]
    ctx = multiprocessing.get_context("fork")
    kills, mid_import, committed = 0, 0, {}
    random.seed(0)
    for round_ in range(24):
        receive, send = ctx.Pipe(duplex=False)
        child = ctx.Process(target=_import_until_killed, args=(path, base, f"r{round_}", send))
        child.start()
        assert receive.poll(20) and receive.recv() == "ready"
        messages = []
        if round_ % 3 == 0:  # one import committed first, however slow the machine is
            while not any(what == "commit" for what, _ in messages):
                assert receive.poll(60), "the child committed no import"
                messages.append(receive.recv())
        time.sleep(random.uniform(0.002, 0.06))  # where in the next import the kill lands
        os.kill(child.pid, signal.SIGKILL)
        child.join()
        assert child.exitcode == -signal.SIGKILL
        kills += 1
        while receive.poll():
            messages.append(receive.recv())
        committed[f"r{round_}"] = [batch for what, batch in messages if what == "commit"]
        mid_import += bool(messages) and messages[-1][0] == "begin"
        with Store(path) as s:
            assert s.integrity_check() == "ok"
            db = s._db()
            assert db.execute("PRAGMA foreign_key_check").fetchall() == []
            per_import = db.execute(
                "SELECT i.source, i.n_runs, count(d.id), sum(length(x.states) = 400 * 3 * 8) FROM imports i "
                "LEFT JOIN demonstrations d ON d.import_id = i.id "
                "LEFT JOIN samples x ON x.demonstration_id = d.id GROUP BY i.id"
            ).fetchall()
            for source, n_runs, n, whole in per_import:
                assert n_runs == n == whole == RUNS_PER_IMPORT, source
            stray = db.execute(
                "SELECT count(*) FROM demonstrations WHERE import_id IS NULL"
            ).fetchone()
            assert stray[0] == 0
            sources = {row[0] for row in per_import}
            for tag, batches in committed.items():  # every import the child saw commit is there
                assert {f"{tag}.{b}" for b in batches} <= sources
    assert kills >= 20
    assert mid_import >= 12, "too few kills landed inside an import to test anything"
    assert sum(len(b) for b in committed.values()) > 0


# --- threads ----------------------------------------------------------------------------------


def test_four_writer_threads_lose_nothing(store: Store, rng: np.random.Generator):
    profile = store.open_profile(store.create_profile("shared").name)
    session = profile.start_session("corridor")
    pairs = [arrays(rng, k=300) for _ in range(4)]
    start = threading.Barrier(5)
    errors: list[BaseException] = []
    stored: list[int] = []

    def write(index: int) -> None:
        try:
            start.wait()
            for _ in range(25):
                run = profile.add_run(
                    pairs[index],
                    outcome="goal",
                    session_id=session,
                    dt=0.05,
                    metadata={"thread": index},
                )
                stored.append(run.id)
        except BaseException as exc:
            errors.append(exc)

    def read() -> None:
        try:
            start.wait()
            for _ in range(30):
                profile.runs()
                profile.dataset()
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(i,)) for i in range(4)] + [
        threading.Thread(target=read)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    runs = profile.runs()
    assert len(runs) == len(set(stored)) == 100
    for run in runs:
        states, _ = profile.samples(run.id)
        assert states.tobytes() == pairs[run.metadata["thread"]][0].tobytes()


def test_threads_creating_profiles_and_wrong_pins_at_once(store: Store):
    errors: list[BaseException] = []
    store.create_profile("target", pin="1357")

    def work(index: int) -> None:
        try:
            for j in range(5):
                store.create_profile(f"t{index}-{j}")
            with pytest.raises(WrongPin):
                store.open_profile("target", pin=f"000{index}")
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert len(store.list_profiles()) == 21
    failures = (
        store._db().execute("SELECT pin_failures FROM profiles WHERE name = 'target'").fetchone()[0]
    )
    assert failures == 4  # every wrong attempt counted, none lost to a race


def _add_runs(path: str, pair) -> None:
    profile = Store(path).open_profile("two")
    for _ in range(20):
        profile.add_run(pair, outcome="goal", dt=0.1)


def test_two_processes_writing_at_once_lose_nothing(tmp_path: Path, rng: np.random.Generator):
    path = str(tmp_path / "two.db")
    with Store(path) as s:
        s.create_profile("two")
    ctx = multiprocessing.get_context("fork")
    children = [ctx.Process(target=_add_runs, args=(path, arrays(rng))) for _ in range(2)]
    for c in children:
        c.start()
    for c in children:
        c.join(30)
        assert c.exitcode == 0
    with Store(path) as s:
        assert len(s.open_profile("two").runs()) == 40


# --- isolation --------------------------------------------------------------------------------


def test_one_profile_never_sees_another_profiles_rows(
    store: Store, rng: np.random.Generator, paper_fit
):
    a = store.open_profile(store.create_profile("anna").name)
    b = store.open_profile(store.create_profile("ben").name)
    a_run = a.add_run(arrays(rng), outcome="goal", dt=0.1, world="corridor")
    b_session = b.start_session("corridor")
    b_run = b.add_run(arrays(rng), outcome="goal", dt=0.1, session_id=b_session)
    b_fail = b.add_run(arrays(rng), outcome="collision", dt=0.1, session_id=b_session)
    b.set_ranking([b_run.id])
    b_model = b.save_model(paper_fit)

    assert [r.id for r in a.runs()] == [a_run.id]
    assert [d.id for d in a.dataset().demonstrations] == [a_run.name]
    assert a.sessions() == [] and a.models() == [] and a.latest_model() is None
    assert a.ranking().kind is None and a.ranking_history() == []
    for call in (
        lambda: a.samples(b_run.id),
        lambda: a.run(b_run.id),
        lambda: a.delete_run(b_run.id),
        lambda: a.set_ranking([b_run.id]),
        lambda: a.set_ratings({b_run.id: 1}, 1),
    ):
        with pytest.raises(RunNotFound):
            call()
    with pytest.raises(SessionNotFound):
        a.add_run(arrays(rng), outcome="goal", dt=0.1, session_id=b_session)
    with pytest.raises(SessionNotFound):
        a.end_session(b_session)
    with pytest.raises(StorageError):
        a.model(b_model.id)
    assert [r.id for r in b.runs()] == [b_run.id, b_fail.id]  # untouched by a's attempts

    # Even a raw insert cannot attach anna's run to ben's session: composite foreign keys.
    with pytest.raises(sqlite3.IntegrityError):
        store._db().execute(
            "INSERT INTO demonstrations (profile_id, session_id, name, dynamics, failed, dt, n_samples, "
            "state_dim, control_dim, created) VALUES (?, ?, 'x', 'unicycle', 0, 0.1, 2, 3, 2, 'now')",
            [a.id, b_session],
        )

    store.delete_profile("anna")
    assert [r.id for r in b.runs()] == [b_run.id, b_fail.id]
    with pytest.raises(ProfileNotFound):
        a.add_run(arrays(rng), outcome="goal", dt=0.1)
    assert store._db().execute("SELECT count(*) FROM samples").fetchone()[0] == 2


def test_a_handle_is_only_made_by_open_profile(store: Store):
    info = store.create_profile("kai", pin="9753")
    with pytest.raises(TypeError):
        casl.ProfileStore(store, info.id, info.name)


def test_a_handle_on_a_deleted_and_recreated_name_stays_dead(
    store: Store, rng: np.random.Generator
):
    old = store.open_profile(store.create_profile("carl").name)
    store.delete_profile("carl")
    new = store.open_profile(store.create_profile("carl").name)
    new.add_run(arrays(rng), outcome="goal", dt=0.1)
    assert old.runs() == []
    with pytest.raises(ProfileNotFound):
        old.start_session("corridor")


# --- PINs -------------------------------------------------------------------------------------


def test_pin_is_stored_only_as_a_salted_scrypt_hash(store: Store, tmp_path: Path):
    store.create_profile("dora", pin="4821")
    store.create_profile("eve", pin="4821")
    hashes = [r[0] for r in store._db().execute("SELECT pin_hash FROM profiles ORDER BY id")]
    assert all(h.startswith("scrypt$16384$8$1$") for h in hashes)
    assert hashes[0] != hashes[1]  # different salts
    store._db().execute("PRAGMA wal_checkpoint(TRUNCATE)")
    assert b"4821" not in (tmp_path / "casl.db").read_bytes()


def test_right_pin_opens_wrong_or_missing_pin_does_not(store: Store):
    store.create_profile("fay", pin="2468")
    assert store.open_profile("fay", pin="2468").name == "fay"
    assert store.open_profile("FAY", pin="2468").name == "fay"  # names are matched ignoring case
    with pytest.raises(WrongPin, match="4 more tries"):
        store.open_profile("fay", pin="2469")
    with pytest.raises(PinRequired):
        store.open_profile("fay")
    with pytest.raises(WrongPin):
        store.open_profile("fay", pin=1234)  # type: ignore[arg-type]
    with pytest.raises(WrongPin):
        store.delete_profile("fay", pin="0000")
    assert store.profile_info("fay").has_pin


def test_repeated_wrong_pins_lock_the_profile_for_a_while_across_restarts(
    tmp_path: Path, clock: FakeClock
):
    path = tmp_path / "locks.db"
    store = Store(path, clock=clock)
    store.create_profile("gus", pin="1111")
    for _ in range(MAX_PIN_ATTEMPTS - 1):
        with pytest.raises(WrongPin):
            store.open_profile("gus", pin="9999")
    with pytest.raises(ProfileLocked) as locked:
        store.open_profile("gus", pin="9999")
    assert locked.value.until == clock.t + LOCKOUT_SECONDS
    store.close()

    store = Store(path, clock=clock)  # a restart does not forget the lock
    clock.t += LOCKOUT_SECONDS - 1
    with pytest.raises(ProfileLocked, match="try again in 1 s"):
        store.open_profile("gus", pin="1111")  # even the right PIN, while locked
    with pytest.raises(ProfileLocked):
        store.delete_profile("gus", pin="1111")
    assert store.profile_info("gus").locked_until is not None
    clock.t += 1
    for _ in range(MAX_PIN_ATTEMPTS):  # the next lockout in a row lasts twice as long
        with pytest.raises((WrongPin, ProfileLocked)):
            store.open_profile("gus", pin="9999")
    clock.t += LOCKOUT_SECONDS
    with pytest.raises(ProfileLocked):
        store.open_profile("gus", pin="1111")
    clock.t += LOCKOUT_SECONDS
    assert store.open_profile("gus", pin="1111").name == "gus"
    with pytest.raises(WrongPin, match="4 more tries"):  # a right PIN reset the count
        store.open_profile("gus", pin="9999")
    store.close()


def test_set_pin_changes_and_removes_the_pin(store: Store):
    profile = store.open_profile(store.create_profile("hal").name)
    profile.set_pin("5555")
    with pytest.raises(PinRequired):
        store.open_profile("hal")
    store.open_profile("hal", pin="5555").set_pin(None)
    assert store.open_profile("hal").name == "hal"
    with pytest.raises(InvalidConfig):
        profile.set_pin("12")  # too short


# --- hostile and malformed input -------------------------------------------------------------

HOSTILE_NAMES = [
    "'; DROP TABLE profiles; --",
    "Robert'); DELETE FROM demonstrations;--",
    "<script>alert(1)</script>",
    '<img src=x onerror="alert(1)">',
    "a&amp;b",
    "",
    " ",
    " lead",
    "trail ",
    "a" * 41,
    "bob\x00",
    "bob\nbob",
    "../../etc/passwd",
    "a\u202eb",
    "back\\slash",
    "semi;colon",
    "100%",
    42,
    None,
    b"bytes",
]


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_hostile_profile_names_are_refused_and_change_nothing(store: Store, name, tmp_path: Path):
    store.create_profile("ivy")
    before = dump(tmp_path / "casl.db")
    with pytest.raises(InvalidProfileName):
        store.create_profile(name)
    with pytest.raises(InvalidProfileName):
        store.open_profile(name)
    assert dump(tmp_path / "casl.db") == before


@pytest.mark.parametrize("name", ["Zoë", "anne-marie", "P. Jones", "user_1", "李雷", "a" * 40])
def test_ordinary_names_are_accepted(store: Store, name: str):
    assert store.create_profile(name).name == name


def test_names_are_unique_ignoring_case_and_unicode_form(store: Store):
    store.create_profile("Zoë")
    for twin in ("zoë", "ZOË", "Zoe\u0308"):
        with pytest.raises(ProfileExists):
            store.create_profile(twin)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"dt": float("nan")}, "dt"),
        ({"dt": -0.1}, "dt"),
        ({"dt": "fast"}, "dt"),
        ({"clearance": float("inf")}, "clearance"),
        ({"assist": "yes"}, "assist"),
        ({"world": "<b>x</b>"}, "world"),
        ({"outcome": "x" * 65}, "outcome"),
        ({"metadata": {"speed": float("nan")}}, "metadata"),
        ({"metadata": {"blob": object()}}, "metadata"),
        ({"dynamics": "hovercraft"}, "dynamics"),
        ({"dynamics": "single_integrator"}, "states"),
        ({"dynamics_params": {"lookahead": -1}}, "dynamics_params"),
    ],
)
def test_bad_run_fields_are_refused_naming_the_field(
    store: Store, rng: np.random.Generator, kwargs, field
):
    profile = store.open_profile(store.create_profile("jo").name)
    args = {"outcome": "goal", "dt": 0.1, **kwargs}
    with pytest.raises(InvalidDemonstration) as err:
        profile.add_run(arrays(rng), **args)
    assert err.value.field == field
    assert profile.runs() == []


@pytest.mark.parametrize(
    "pair",
    [
        (np.full((5, 3), np.inf), np.zeros((5, 2))),
        (np.zeros((5, 3)), np.zeros((4, 2))),
        (np.zeros((1, 3)), np.zeros((1, 2))),
        ([["a", "b", "c"]] * 3, np.zeros((3, 2))),
        (np.zeros(6), np.zeros(6)),
    ],
)
def test_bad_samples_are_refused(store: Store, pair):
    profile = store.open_profile(store.create_profile("kim").name)
    with pytest.raises(InvalidDemonstration):
        profile.add_run(pair, outcome="goal", dt=0.1)
    assert profile.runs() == []


def test_huge_finite_numbers_are_stored_exactly(store: Store):
    profile = store.open_profile(store.create_profile("lou").name)
    states = np.array([[1e308, -1e308, 5e-324], [np.finfo(float).max, 0.0, -0.0]])
    run = profile.add_run((states, np.zeros((2, 2))), outcome="goal", dt=1e-9, clearance=1e300)
    assert profile.samples(run.id)[0].tobytes() == states.tobytes()
    assert profile.run(run.id).clearance == 1e300


def test_an_import_failing_at_its_last_run_stores_nothing(
    store: Store, rng: np.random.Generator, tmp_path: Path
):
    profile = store.open_profile(store.create_profile("max").name)
    demos = [
        casl.Demonstration(
            id=f"d{j}",
            label="safe",
            reward=1.0,
            states=rng.normal(size=(20, 3)),
            controls=rng.normal(size=(20, 2)),
            rank=j,
        )
        for j in range(3)
    ]
    demos.append(
        casl.Demonstration(
            id="huge",
            label="safe",
            reward=1.0,
            states=np.zeros((2, 3)),
            controls=np.zeros((2, 2)),
            rank=2**70,
        )
    )
    before = dump(tmp_path / "casl.db")
    with pytest.raises(InvalidDemonstration) as err:
        profile.import_dataset(casl.Dataset(dynamics="unicycle", dt=0.1, demonstrations=demos))
    assert (err.value.demonstration, err.value.field) == ("huge", "rank")
    assert dump(tmp_path / "casl.db") == before


def test_importing_the_same_runs_twice_is_refused_whole(store: Store, paper_data: casl.Dataset):
    profile = store.open_profile(store.create_profile("ned").name)
    profile.import_dataset(paper_data)
    with pytest.raises(InvalidDemonstration, match="nothing was imported"):
        profile.import_dataset(paper_data)
    assert len(profile.runs()) == len(paper_data.demonstrations)
    assert len(store._db().execute("SELECT * FROM imports").fetchall()) == 1


def test_a_3d_dataset_is_refused_by_a_profile_saying_profiles_hold_planar_runs(store: Store):
    profile = store.open_profile(store.create_profile("arm").name)
    with pytest.raises(InvalidDemonstration, match="a profile holds planar runs") as refused:
        profile.import_dataset(casl.arm_dataset(seed=0))
    assert "got 3 and 3" in str(refused.value) and profile.runs() == []


# --- rankings and the labels the fit sees ------------------------------------------------------


def labels(profile) -> dict[str, tuple[str, float]]:
    return {d.id: (d.label, d.reward) for d in profile.dataset().demonstrations}


def test_ranking_orders_rewards_and_the_threshold_makes_semisafe(
    store: Store, rng: np.random.Generator
):
    p = store.open_profile(store.create_profile("olga").name)
    runs = [p.add_run(arrays(rng), outcome="goal", dt=0.1, clearance=c) for c in (0.5, 0.1, 0.3)]
    crash = p.add_run(arrays(rng), outcome="collision", dt=0.1)
    p.set_ranking([runs[1].id, [runs[2].id, runs[0].id]], comfortable_from=1)
    got = labels(p)
    assert got[runs[1].name] == ("semisafe", 0.1)
    assert got[runs[2].name] == got[runs[0].name] == ("safe", 1.5)
    assert got[crash.name] == ("failure", -0.5)
    assert p.ranking().order == (
        (runs[1].id,),
        (runs[0].id, runs[2].id),
    )  # a group lists ids in order
    assert [d.rank for d in p.dataset().demonstrations] == [1, 0, 1, None]
    with pytest.raises(InvalidConfig, match="only successful runs"):
        p.set_ranking([crash.id])
    with pytest.raises(InvalidConfig, match="twice"):
        p.set_ranking([runs[0].id, runs[0].id])
    with pytest.raises(InvalidConfig):
        p.set_ranking([runs[0].id], comfortable_from=2)


def test_runs_left_out_of_a_scripts_order_are_placed_by_minimum_clearance(
    store: Store, rng: np.random.Generator
):
    p = store.open_profile(store.create_profile("pat").name)
    low, high = (p.add_run(arrays(rng), outcome="goal", dt=0.1, clearance=c) for c in (0.1, 0.9))
    assert labels(p) == {
        low.name: ("safe", 0.8),
        high.name: ("safe", 0.8),
    }  # no ranking: the app's rule counts every unrated run as a 3
    p.set_ranking([low.id, high.id], comfortable_from=1)
    middle = p.add_run(arrays(rng), outcome="goal", dt=0.1, clearance=0.5)
    unknown = p.add_run(arrays(rng), outcome="goal", dt=0.1)
    got = labels(p)
    assert got[unknown.name] == ("semisafe", 0.1)  # unknown clearance: the least safe
    assert got[low.name][0] == "semisafe"
    assert got[middle.name] == ("safe", pytest.approx(0.1 + 1.4 * 2 / 3))
    assert got[high.name] == ("safe", 1.5)


def test_deleting_a_ranked_run_keeps_the_others_order_and_threshold(
    store: Store, rng: np.random.Generator
):
    p = store.open_profile(store.create_profile("quin").name)
    a, b, c = (p.add_run(arrays(rng), outcome="goal", dt=0.1) for _ in range(3))
    p.set_ranking([a.id, b.id, c.id], comfortable_from=2)
    p.delete_run(a.id)
    assert p.ranking().order == ((b.id,), (c.id,)) and p.ranking().comfortable_from == 1
    assert labels(p) == {b.name: ("semisafe", 0.1), c.name: ("safe", 1.5)}
    with pytest.raises(RunNotFound):
        p.delete_run(a.id)


def test_ratings_and_the_history_of_ranking_changes(store: Store, rng: np.random.Generator):
    p = store.open_profile(store.create_profile("rae").name)
    a, b, c = (p.add_run(arrays(rng), outcome="goal", dt=0.1) for _ in range(3))
    p.set_ranking([a.id, b.id, c.id])
    p.set_ratings({a.id: 5, b.id: 1, c.id: 5}, comfortable_from=3)
    got = labels(p)
    assert got[b.name] == ("semisafe", 0.1) and got[a.name] == got[c.name] == ("safe", 1.5)
    assert p.ranking().ratings == {a.id: 5, b.id: 1, c.id: 5}
    p.clear_ranking()
    assert p.ranking().kind is None
    assert [h.kind for h in p.ranking_history()] == ["order", "ratings", "cleared"]
    assert p.ranking_history()[1].entries == {str(a.id): 5, str(b.id): 1, str(c.id): 5}
    with pytest.raises(InvalidConfig):
        p.set_ratings({a.id: 2**64}, comfortable_from=1)


def test_imported_rewards_are_kept_until_the_user_ranks(store: Store, paper_data: casl.Dataset):
    p = store.open_profile(store.create_profile("sam").name)
    p.import_dataset(paper_data)
    original = {d.id: (d.label, d.reward) for d in paper_data.demonstrations}
    assert labels(p) == original
    ok = [r for r in p.runs() if not r.failed]
    p.set_ranking([r.id for r in ok], comfortable_from=0)
    assert {lab for lab, _ in labels(p).values()} == {"safe", "failure"}


def test_runs_of_other_dynamics_need_a_world_filter(store: Store, rng: np.random.Generator):
    p = store.open_profile(store.create_profile("tia").name)
    p.add_run(arrays(rng, n=3), outcome="goal", dt=0.1, world="corridor")
    p.add_run(arrays(rng, n=2), outcome="goal", dt=0.1, world="square")
    with pytest.raises(InvalidDemonstration, match="pick one world"):
        p.dataset()
    assert p.dataset("square").dynamics == "single_integrator"


# --- sessions and models ---------------------------------------------------------------------


def test_sessions_give_their_world_to_their_runs(store: Store, rng: np.random.Generator):
    p = store.open_profile(store.create_profile("uma").name)
    sid = p.start_session("corridor")
    run = p.add_run(arrays(rng), outcome="goal", dt=0.1, session_id=sid, assist=True)
    assert (run.world, run.session_id, run.assist) == ("corridor", sid, True)
    with pytest.raises(InvalidDemonstration):
        p.add_run(arrays(rng), outcome="goal", dt=0.1, session_id=sid, world="elsewhere")
    p.end_session(sid)
    [session] = p.sessions()
    assert session["ended"] is not None and session["n_runs"] == 1


def test_a_stored_fit_evaluates_like_the_fitted_one(store: Store, paper_data: casl.Dataset):
    p = store.open_profile(store.create_profile("vic").name)
    p.import_dataset(paper_data)
    dataset, run_ids = p.dataset_with_run_ids()
    result = casl.fit(dataset)  # storage stores: the caller fits (the CLI, the app)
    stored = p.save_model(result, run_ids=run_ids)
    assert stored.run_ids == run_ids == tuple(r.id for r in p.runs())
    assert [d.id for d in dataset.demonstrations] == [r.name for r in p.runs()]
    assert stored.status == result.status and stored.n_centers == result.n_centers
    points = np.random.default_rng(1).random((50, 2))
    assert np.array_equal(p.latest_model().h(points), result.model.h(points))
    assert [m.id for m in p.models()] == [stored.id]


def test_latest_model_can_be_asked_per_world(store: Store, paper_data: casl.Dataset):
    p = store.open_profile(store.create_profile("wes").name)
    result = casl.fit(paper_data)
    first = p.save_model(result, world="doorway")
    second = p.save_model(result.model, world="paper")
    assert (first.world, second.world) == ("doorway", "paper")
    assert p.latest_model("doorway") is not None and p.latest_model("cluttered") is None
    assert [m.world for m in p.models()] == ["doorway", "paper"]
    with pytest.raises(StorageError, match="no model for world 'cluttered'"):
        p.export_model(store.path.parent / "m.json", world="cluttered")


def test_a_database_from_before_model_worlds_opens_and_keeps_its_models(tmp_path: Path, paper_data):
    from sqlite_utils import Database
    from sqlite_utils.migrations import Migrations

    from casl.storage import m001_initial

    path = tmp_path / "old.db"
    old = Migrations("casl")
    old()(m001_initial)
    old.apply(Database(path))
    with Store(path) as s:
        p = s.open_profile(s.create_profile("old timer").name)
        p.save_model(casl.fit(paper_data))
        assert p.models()[0].world is None
        assert p.latest_model() is not None and p.latest_model("paper") is None


# -- one model per world, stopped runs, deleting one run ---------------------------------------


def unicycle_runs(prefix: str, world: str | None, lookahead: float) -> casl.Dataset:
    demos = [
        casl.Demonstration(
            id=f"{prefix}-{i}",
            label="safe",
            reward=1.0 + i,
            states=[[0.1 * k, 0.2 * i, 0.0] for k in range(5)],
            controls=[[0.5, 0.0]] * 5,
        )
        for i in range(3)
    ]
    extra = {"world": world} if world is not None else {}
    return casl.Dataset(
        dynamics="unicycle",
        dynamics_params={"lookahead": lookahead},
        dt=0.1,
        demonstrations=demos,
        **extra,
    )


def test_an_import_whose_dynamics_differ_from_the_world_is_refused_in_the_same_transaction(
    store, tmp_path
):
    store.create_profile("una")
    profile = store.open_profile("una")
    profile.import_dataset(unicycle_runs("a", "paper", 0.3))
    before = list(sqlite3.connect(tmp_path / "casl.db").iterdump())
    with pytest.raises(InvalidDemonstration, match=r"lookahead 0\.5, not 0\.3.*nothing was stored"):
        profile.import_dataset(unicycle_runs("b", "paper", 0.5))
    assert list(sqlite3.connect(tmp_path / "casl.db").iterdump()) == before
    assert len(profile.dataset("paper").demonstrations) == 3  # the world still loads
    profile.import_dataset(unicycle_runs("c", "doorway", 0.5))  # another world is another model


def test_a_run_with_another_model_than_its_world_is_refused(store, rng):
    store.create_profile("vic")
    profile = store.open_profile("vic")
    profile.add_run(
        arrays(rng), outcome="goal", dt=0.1, world="paper", dynamics_params={"lookahead": 0.3}
    )
    with pytest.raises(InvalidDemonstration, match="share one model"):
        profile.add_run(
            arrays(rng), outcome="goal", dt=0.1, world="paper", dynamics_params={"lookahead": 0.5}
        )
    # the same model spelled with its defaults is the same model
    profile.add_run(arrays(rng), outcome="goal", dt=0.1, world="paper", dynamics_params={})


def test_a_dataset_that_names_its_world_tags_its_runs(store):
    store.create_profile("wes")
    profile = store.open_profile("wes")
    profile.import_dataset(unicycle_runs("a", "paper", 0.3))
    assert {r.world for r in profile.runs()} == {"paper"}
    assert len(profile.export_dataset(world="paper").demonstrations) == 3


def test_stopped_runs_enter_the_fit_only_once_rated(store, rng):
    store.create_profile("xan")
    profile = store.open_profile("xan")
    goal = profile.add_run(arrays(rng), outcome="goal", dt=0.1, world="paper", clearance=0.5)
    stopped = profile.add_run(arrays(rng), outcome="stopped", dt=0.1, world="paper", clearance=0.9)
    crash = profile.add_run(arrays(rng), outcome="collision", dt=0.1, world="paper")
    names = {d.id for d in profile.dataset("paper").demonstrations}
    assert names == {goal.name, crash.name}
    _, run_ids = profile.dataset_with_run_ids("paper")
    assert stopped.id not in run_ids
    profile.set_ratings({stopped.id: 2, goal.id: 4}, 3)
    labelled = {d.id: d.label for d in profile.dataset("paper").demonstrations}
    assert labelled == {goal.name: "safe", stopped.name: "semisafe", crash.name: "failure"}


def test_a_timed_out_run_is_kept_but_enters_the_fit_only_once_rated(store, rng):
    store.create_profile("tim")
    profile = store.open_profile("tim")
    goal = profile.add_run(arrays(rng), outcome="goal", dt=0.1, world="paper", clearance=0.5)
    held = profile.add_run(arrays(rng), outcome="timeout", dt=0.1, world="paper", clearance=0.9)
    assert not held.failed and [r.outcome for r in profile.runs("paper")] == ["goal", "timeout"]
    dataset, run_ids = profile.dataset_with_run_ids("paper")
    assert [d.id for d in dataset.demonstrations] == [goal.name] and held.id not in run_ids
    assert [d.id for d in profile.export_dataset(world="paper").demonstrations] == [goal.name]
    profile.set_ratings({held.id: 2, goal.id: 4}, 3)
    labelled = {d.id: (d.label, d.outcome) for d in profile.dataset("paper").demonstrations}
    assert labelled == {goal.name: ("safe", "goal"), held.name: ("semisafe", "timeout")}


def _a_database_before_timed_out_runs(path: Path, rows: list[tuple[str | None, int, float]]):
    """A file at m003 with one run per ``(outcome, n_samples, dt)`` (a recorded run: no label)."""
    from sqlite_utils import Database
    from sqlite_utils.migrations import Migrations

    from casl.storage.schema import m001_initial, m002_model_world, m003_history_of_deletions

    old = Migrations("casl")
    for step in (m001_initial, m002_model_world, m003_history_of_deletions):
        old()(step)
    db = Database(path)
    old.apply(db)
    db.execute("INSERT INTO profiles (name, name_key, created) VALUES ('old', 'old', 'then')")
    for i, (outcome, n, dt) in enumerate(rows):
        db.execute(
            "INSERT INTO demonstrations (profile_id, name, world, dynamics, outcome, failed, dt, "
            "n_samples, state_dim, control_dim, created) VALUES (1, ?, 'paper', 'unicycle', ?, "
            "?, ?, ?, 3, 2, 'then')",
            [f"run-{i}", outcome, int(outcome == "collision"), dt, n],
        )
        samples = np.zeros((n, 3)).astype("<f8").tobytes(), np.zeros((n, 2)).astype("<f8").tobytes()
        db.execute("INSERT INTO samples VALUES (?, ?, ?)", [i + 1, *samples])
    db.conn.commit()
    db.close()


def test_runs_that_lasted_the_apps_whole_time_limit_are_migrated_to_timed_out(tmp_path: Path):
    path = tmp_path / "old.db"
    limit = 9001  # samples of a run held for 180 s at 50 Hz (the app's limit and step)
    _a_database_before_timed_out_runs(
        path,
        [
            ("stopped", limit, 0.02),  # ended by the limit, stored as stopped
            (None, 1801, 0.1),  # ended by the limit, no outcome
            ("timeout", limit, 0.02),  # already right
            ("stopped", limit - 2, 0.02),  # stopped by the driver 0.04 s before the limit
            ("goal", limit, 0.02),  # reached the goal at the last step: a success
            ("collision", limit, 0.02),  # a failure stays one
        ],
    )
    with Store(path) as s:
        profile = s.open_profile("old")
        outcomes = [r.outcome for r in profile.runs()]
        assert outcomes == ["timeout", "timeout", "timeout", "stopped", "goal", "collision"]
        fitted = [d.id for d in profile.dataset("paper").demonstrations]
        assert fitted == ["run-4", "run-5"]  # the goal and the crash; held and stopped runs wait


def test_deleting_a_run_is_recorded_in_the_ranking_history(store, rng):
    store.create_profile("yan")
    profile = store.open_profile("yan")
    a = profile.add_run(arrays(rng), outcome="goal", dt=0.1, world="paper")
    b = profile.add_run(arrays(rng), outcome="goal", dt=0.1, world="paper")
    profile.set_ratings({a.id: 5, b.id: 2}, 3)
    gone = profile.delete_run(b.id)
    assert gone.name == b.name and [r.id for r in profile.runs()] == [a.id]
    history = profile.ranking_history()
    assert [h.kind for h in history] == ["ratings", "deleted"]
    assert history[-1].entries == {
        "run": b.id,
        "name": b.name,
        "world": "paper",
        "outcome": "goal",
        "rating": 2,
        "rank": None,
    }
    assert profile.ranking().ratings == {a.id: 5}
    with pytest.raises(RunNotFound):
        profile.delete_run(b.id)


def test_rating_a_run_too_close_keeps_it_below_the_unrated_runs(store, rng):
    p = store.open_profile(store.create_profile("zed").name)
    runs = [p.add_run(arrays(rng), outcome="goal", dt=0.1, world="paper") for _ in range(6)]
    p.rate(runs[0].id, 2)  # "too close"; the threshold is left alone
    got = labels(p)
    assert got[runs[0].name] == ("semisafe", pytest.approx(0.45))  # not up to the top reward
    assert all(got[r.name] == ("safe", pytest.approx(0.8)) for r in runs[1:])  # unrated: a 3
    assert p.ranking().comfortable_from == 3
    p.rate(runs[5].id, 5)
    assert labels(p)[runs[5].name] == ("safe", pytest.approx(1.5))
    assert [d.number for d in p.dataset().demonstrations] == [1, 2, 3, 4, 5, 6]
    with pytest.raises(InvalidConfig, match="a rating is one of"):
        p.rate(runs[1].id, 0)
