"""The truth about contacts: each failed run's contact gets the exact penalty for every
dynamics; one that still ends at h >= 0 is listed by FitResult, the model file and casl fit; the
timings of a fit that solved twice are both solves'."""

from __future__ import annotations

import json

import numpy as np
import pytest

import casl
import casl.learner.fitting
from casl.cli import main
from casl.learner import build_program


def _runs(contact_on_safe: bool, dim: int = 2) -> casl.Dataset:
    """A safe pass along y = 0 and a failed run beside it at y = 0.3 whose recorded contact is
    either on the safe pass itself (no h can be both >= 1 and < 0 there) or beside its end."""
    t = np.linspace(0.0, 1.0, 21)
    zeros = np.zeros((len(t), dim - 2))
    safe = np.column_stack([t, np.zeros_like(t), zeros])
    failed = np.column_stack([t[:11], np.full(11, 0.3), zeros[:11]])
    contact = safe[10] if contact_on_safe else np.array([0.55, 0.3, *np.zeros(dim - 2)])
    return casl.Dataset(
        dt=0.1,
        demonstrations=[
            {"id": "s", "label": "safe", "reward": 1.0, "states": safe},
            {
                "id": "f",
                "label": "failure",
                "reward": -0.5,
                "states": failed,
                "metadata": {"contact": contact.tolist()},
            },
        ],
    )


@pytest.mark.parametrize("dim", [2, 3])
def test_a_recorded_contact_is_the_contact_for_the_single_integrator_too(dim):
    ds = _runs(contact_on_safe=False, dim=dim)
    result = casl.fit(ds, casl.FitConfig(sigma=0.1))
    np.testing.assert_allclose(result.credit.contact_points[0], ds.failures[0].metadata["contact"])
    assert result.credit.contacts_blamed.all() and result.contacts_missed == ()
    assert result.model.info["fit"]["contacts_missed"] == []


def test_a_contact_no_h_can_blame_is_listed_by_the_result_the_file_and_casl_fit(tmp_path, capsys):
    ds = _runs(contact_on_safe=True)
    result = casl.fit(ds, casl.FitConfig(sigma=0.1))
    assert result.status == "optimal" and result.contacts_missed == ("f",)
    data, model = tmp_path / "d.json", tmp_path / "m.json"
    ds.save(data)
    assert main(["fit", str(data), "-o", str(model), "--sigma", "0.1"]) == 0
    err = capsys.readouterr().err
    assert "1 failed run(s) still end at h >= 0 at their contact: f" in err
    fit = json.loads(model.read_text())["fit"]
    assert fit["contacts_missed"] == ["f"] and fit["solves"] == 2


def test_the_timings_of_a_refit_are_both_solves_and_both_builds(monkeypatch):
    ds = _runs(contact_on_safe=True)
    solves, builds = [], []
    real_solve, real_build = casl.learner.fitting.solve, casl.learner.fitting.build_program

    def solve(program):
        solution = real_solve(program)
        solves.append(solution.solve_time)
        return solution

    def build(*args, **kwargs):
        program = real_build(*args, **kwargs)
        builds.append(program.build_time)
        return program

    monkeypatch.setattr(casl.learner.fitting, "solve", solve)
    monkeypatch.setattr(casl.learner.fitting, "build_program", build)
    result = casl.fit(ds, casl.FitConfig(sigma=0.1))
    assert len(solves) == len(builds) == 2
    assert result.solve_time == pytest.approx(sum(solves))
    assert result.build_time == pytest.approx(sum(builds))
    timings = result.model.info["fit"]["timings"]
    assert timings == {"build_s": result.build_time, "solve_s": result.solve_time}


def test_without_a_refit_the_timings_are_the_one_solve(paper_data):
    program = build_program(paper_data, casl.FitConfig())
    result = casl.fit(paper_data, casl.FitConfig())
    assert result.model.info["fit"]["solves"] == 1
    assert result.program.n_theta == program.n_theta
