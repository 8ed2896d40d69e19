"""The mutation checks cannot rot: every mutation of ``benchmarks/check_mutants_appearance.py`` still applies to
today's sources (its source text is in its file exactly once, its test file exists), and a fast subset is run
here: those mutants are killed, and the harness reports a change without effect as SURVIVED (it is not a check
that always says KILLED). The whole list: ``make mutants``."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _harness():
    spec = importlib.util.spec_from_file_location("check_mutants", ROOT / "benchmarks" / "check_mutants_appearance.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


H = _harness()


@pytest.mark.parametrize("mutant", H.MUTANTS, ids=[m.name for m in H.MUTANTS])
def test_every_mutation_still_applies(mutant):
    assert H.stale_reason(mutant) is None, f"mutation {mutant.name!r} no longer applies: {H.stale_reason(mutant)}"
    assert mutant.old != mutant.new


def test_a_stale_mutation_is_reported_as_one(tmp_path):
    m = H.MUTANTS[0]
    assert H.stale_reason(m._replace(old=m.old + " (changed since)")) is not None
    assert "times, not once" in H.stale_reason(m._replace(old="\n"))  # a text found many times
    outcome, detail = H.run_mutant(m._replace(file="src/reidmot/no_such_module.py"), tmp_path / "src")
    assert outcome == "STALE" and "does not exist" in detail


def test_the_fast_mutants_are_killed_and_a_change_without_effect_survives():
    fast = [m for m in H.MUTANTS if m.name in H.FAST]
    assert len(fast) == len(H.FAST)
    no_effect = fast[0]._replace(name="a comment added", new=fast[0].old + "  # no effect")
    results = H.check([*fast, no_effect], log=lambda s: None)
    assert {n: o for n, (o, _) in results.items()} == {**dict.fromkeys(H.FAST, "KILLED"), "a comment added": "SURVIVED"}
