r"""Profiles, sessions, runs, rankings and fitted models in one SQLite file.

Each person who teaches the chair has a *profile*; everything else belongs to exactly one profile.
The schema is applied with sqlite-utils ``Migrations`` whenever a :class:`Store` opens a file (see
``docs/storage.md`` for the tables). Connections run in WAL mode with foreign keys on,
``synchronous=FULL`` and a busy timeout.

Public API (everything raises :class:`casl.CaslError` subclasses, see :mod:`casl.core.errors`)::

    store = Store(path=None, *, clock=time.time, busy_timeout=30.0, power_safe=True)
    # path None: default_db_path()
    store.create_profile(name, pin=None) -> ProfileInfo
    store.list_profiles() -> list[ProfileInfo]
    store.profile_info(name) -> ProfileInfo
    store.open_profile(name, pin=None) -> ProfileStore  # checks the PIN, counts wrong ones
    store.delete_profile(name, pin=None)                # the PIN too, if the profile has one
    store.close()                                       # or use ``with Store(...) as store:``

    profile = store.open_profile("alice", pin="2468")
    profile.start_session(world) -> int;  profile.end_session(session_id);  profile.sessions()
    profile.add_run(demo_or_arrays, *, outcome=None, session_id=None, world=None, assist=None,
                    dt=None, clearance=None, dynamics=None, dynamics_params=None,
                    metadata=None) -> StoredRun
    profile.runs(world=None) -> list[StoredRun];  profile.run(run_id);  profile.samples(run_id)
    profile.delete_run(run_id)
    profile.set_ranking(order, comfortable_from=None);  profile.set_ratings(ratings, comfortable_from)
    profile.clear_ranking();  profile.ranking() -> Ranking;  profile.ranking_history()
    profile.dataset(world=None, *, rewards=None) -> casl.Dataset
    profile.dataset_with_run_ids(world=None, *, rewards=None) -> tuple[casl.Dataset, tuple[int, ...]]
    profile.import_dataset(dataset, *, source=None) -> list[StoredRun]   # all or nothing
    profile.export_dataset(path=None, *, world=None, rewards=None) -> casl.Dataset
    profile.save_model(result_or_model, *, run_ids=None, metrics=None) -> StoredModel
    profile.latest_model() -> SafetyModel | None;  profile.model(model_id);  profile.models()
    profile.export_model(path) -> SafetyModel
    profile.set_pin(pin)                                # None removes it

**Threads.** A :class:`Store` and its :class:`ProfileStore` handles may be shared by any number of
threads: every thread gets its own SQLite connection (``threading.local``), writers in one process
take turns on a lock and open their transaction with ``BEGIN IMMEDIATE`` (so another process's
writer makes them wait for the busy timeout instead of failing with "database is locked"); readers
never wait in WAL mode and see one consistent snapshot per call. Do not share a store across
``fork()``: open a new one in the child.

**Durability.** Every call that writes is one transaction: a run and its samples, a whole import, a
ranking change and its history row. After a crash (a killed process or a power cut) each of them
is either all there or not there at all; with the default ``power_safe=True``
(``synchronous=FULL``) a call that has returned also survives a power cut.

**Isolation.** A :class:`ProfileStore` is only made by :meth:`Store.open_profile`, which checks the
PIN; every query it runs is filtered by its profile id, and run, session and model ids of another
profile are reported as not found. Sessions and imports are tied to runs by composite foreign keys
``(id, profile_id)``, so not even a bug here could attach one profile's run to another's session.
Profile names are validated (:func:`validate_profile_name`) and only ever passed as SQL parameters.

**PINs.** Stored only as a salted ``hashlib.scrypt`` hash (n=2**14, r=8, p=1), compared with
``hmac.compare_digest``. After ``MAX_PIN_ATTEMPTS`` (5) wrong PINs in a row the profile is locked
for ``LOCKOUT_SECONDS`` (5 min); each further lockout in a row doubles it, up to a day. While
locked, even the right PIN is refused (:class:`casl.core.errors.ProfileLocked` says until when). The
counters live in the database, so they survive restarts; a right PIN resets them.

**Labels and rewards of** :meth:`ProfileStore.dataset` **(the rule the fit sees**, in
:mod:`casl.storage.labels` **and** :func:`casl.data.rewards.partial_ranking_rewards`\ **).**

1. *No ranking set and every successful run carries its own reward* (an imported dataset): every run
   keeps the label and reward it came with; a failure without one gets ``r_f``.
2. *Otherwise* :func:`casl.data.rewards.ranking_rewards`: failures get ``r_f``; successful runs are
ordered
   by the user's ranking (:meth:`ProfileStore.set_ranking`) or ratings
   (:meth:`ProfileStore.set_ratings`). **A successful run the user has not ranked** is placed by its
   minimum clearance: before ranked group ``p``, where ``p`` is the number of ranked groups whose mean
   clearance is below the run's own (unranked runs among themselves by clearance; an unknown
   clearance counts as the lowest). It is ``semisafe`` if it lands before the user's "comfortable
   from" threshold. With no ranking at all every successful run is ordered by clearance and ``safe``.

A run is a failure if it was given the label ``failure`` or, recorded without a label, its outcome
is one of :data:`FAILURE_OUTCOMES` (``collision``, ``failure``). A run whose outcome is one of
:data:`FIT_ONCE_RATED` (``stopped``, ``timeout``: it reached neither the goal nor an obstacle) is
stored and listed, and enters the fit only once rated or ranked.

**Modules.** :mod:`~casl.storage.store` (:class:`Store`, the file, profile names),
:mod:`~casl.storage.profile` (:class:`ProfileStore`), :mod:`~casl.storage.schema` (the migrations),
:mod:`~casl.storage.connection` (per-thread connections, transactions), :mod:`~casl.storage.pins`
(hashing and lockout), :mod:`~casl.storage.runs` (a run as rows and sample bytes),
:mod:`~casl.storage.labels` (stored runs to a labelled dataset), :mod:`~casl.storage.records` (the
records handed back), :mod:`~casl.storage.checks` (input checks, atomic file writes).
"""

# Also importable from here, as from the single module this package replaced: BUSY_TIMEOUT_S,
# MAX_LOCKOUT_SECONDS, NAME_MAX, PIN_MAX, PIN_MIN, migrations, m001_initial, m002_model_world.
from casl.storage.pins import LOCKOUT_SECONDS, MAX_PIN_ATTEMPTS
from casl.storage.pins import MAX_LOCKOUT_SECONDS as MAX_LOCKOUT_SECONDS
from casl.storage.pins import PIN_MAX as PIN_MAX
from casl.storage.pins import PIN_MIN as PIN_MIN
from casl.storage.profile import ProfileStore
from casl.storage.records import ProfileInfo, Ranking, RankingChange, StoredModel, StoredRun
from casl.storage.runs import FAILURE_OUTCOMES, FIT_ONCE_RATED
from casl.storage.schema import m001_initial as m001_initial
from casl.storage.schema import m002_model_world as m002_model_world
from casl.storage.schema import migrations as migrations
from casl.storage.store import BUSY_TIMEOUT_S as BUSY_TIMEOUT_S
from casl.storage.store import NAME_MAX as NAME_MAX
from casl.storage.store import Store, default_db_path, validate_profile_name

__all__ = [
    "FAILURE_OUTCOMES",
    "FIT_ONCE_RATED",
    "LOCKOUT_SECONDS",
    "MAX_PIN_ATTEMPTS",
    "ProfileInfo",
    "ProfileStore",
    "Ranking",
    "RankingChange",
    "Store",
    "StoredModel",
    "StoredRun",
    "default_db_path",
    "validate_profile_name",
]
