"""app.tokens: resume tokens expire after their time unused, keep a note for the tab that comes
back, and the janitor's sweep names the idle ones (a clock stepped by hand, no waiting)."""

from __future__ import annotations

from app.tokens import RESUME_SECONDS, ResumeTokens


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_a_token_is_valid_until_its_time_unused_has_passed_and_use_renews_it():
    clock = Clock()
    tokens = ResumeTokens(clock)
    token = tokens.new()
    tokens.remember(token, 7, "paper", 3)
    clock.now = RESUME_SECONDS - 1
    entry = tokens.valid(token)
    assert entry is not None and (entry.profile_id, entry.world, entry.storage_session) == (
        7,
        "paper",
        3,
    )
    clock.now += RESUME_SECONDS - 1  # renewed by that use
    assert tokens.valid(token) is not None
    clock.now += RESUME_SECONDS + 1
    assert tokens.valid(token) is None


def test_a_note_waits_for_the_tab_that_comes_back_once_and_survives_a_new_world():
    tokens = ResumeTokens(Clock())
    assert not tokens.leave_note("unknown", "lost")  # no token, no note kept
    token = tokens.new()
    tokens.remember(token, 1, "paper", None)
    assert tokens.leave_note(token, "The run you were recording was discarded.")
    tokens.remember(token, 1, "doorway", None)  # the tab moved on before it came back
    assert tokens.take_note(token) == "The run you were recording was discarded."
    assert tokens.take_note(token) is None


def test_the_sweep_names_idle_tokens_no_tab_holds_and_drops_expired_ones():
    clock = Clock()
    tokens = ResumeTokens(clock)
    held, idle, old = tokens.new(), tokens.new(), tokens.new()
    tokens.remember(old, 3, "paper", 30)
    clock.now = RESUME_SECONDS + 10
    for token, profile in ((held, 1), (idle, 2)):
        tokens.remember(token, profile, "paper", profile * 10)
    clock.now += 100
    stale = tokens.sweep(live={held}, idle=50)
    assert sorted(e.profile_id for e in stale) == [2, 3]
    assert tokens.valid(old) is None and tokens.valid(idle) is not None
    tokens.forget(idle)
    assert tokens.valid(idle) is None
