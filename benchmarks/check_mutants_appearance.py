"""Mutation check: apply one mutation at a time, run the tests named for it, expect them to fail.

The mutations of the issue-10 tests (docs/association.md) and of issue 22's checks (one writer per results folder,
evaluation beside metrics.json, calibrate counting each crop once, yaw wrapping, calibrations checked first,
corrupt bags, backend parity). Each one is applied to a private copy of ``src/`` (never to the working tree, so an
interrupted check leaves nothing mutated and others editing the tree are not disturbed); its tests run against the
copy (``PYTHONPATH``). From the repository root:

    python benchmarks/check_mutants_appearance.py [substring of a mutation name ...]    # or: make mutants

Every outcome other than KILLED fails the check (exit 1): SURVIVED (the tests passed with the mutation), STALE
(the mutation's source text is no longer in its file exactly once: the code changed, so update the mutation),
NO TESTS (its ``-k`` expression selects no test) and ERROR (the tests could not run).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
TR = "src/reidmot/tracking/"
SEM = "tests/test_appearance_semantics.py"
TRK = "tests/test_tracker.py"


class Mutant(NamedTuple):
    name: str
    file: str  # relative to the repository root, under src/
    old: str  # source text, present exactly once
    new: str
    tests: str  # test file
    expr: str  # -k expression of the tests that must fail


MUTANTS = [Mutant(*m) for m in [
    ("P0 velocity 1e4 -> 1e2", TR + "kalman.py", "p0_velocity: float = 1e4", "p0_velocity: float = 1e2", SEM, "noise"),
    ("Q velocity 0.01 -> 0.5", TR + "kalman.py", "q_velocity: float = 0.01", "q_velocity: float = 0.5", SEM, "noise"),
    ("EMA default convention old (EMAMemory)", TR + "memory.py", 'alpha: float = 0.9, convention: str = "new"',
     'alpha: float = 0.9, convention: str = "old"', SEM, "ema"),
    ("EMA default convention old (build_memory)", TR + "memory.py", 'ema_convention: str = "new") ->',
     'ema_convention: str = "old") ->', SEM, "ema"),
    ("EMA default convention old (TrackerConfig)", TR + "config.py", '    ema_convention: str = "new"',
     '    ema_convention: str = "old"', SEM, "ema"),
    ("emb similarity threshold ignored", TR + "association.py", "(sim >= config.emb_threshold) & may_recover,",
     "may_recover,", TRK, "emb_similarity_threshold"),
    ("two-step distance gate always rejects", TR + "association.py", "<= config.two_step_max_distance", "< -1.0",
     SEM, "distance_gate"),
    ("CMA -> fixed 0.5/0.5 average", TR + "memory.py", "return (n - 1) / n * old + new / n",
     "return 0.5 * old + 0.5 * new", SEM, "cma"),
    ("embeddings misaligned when crops are skipped", "src/reidmot/online/appearance.py", "rows[used] = emb",
     "rows[:len(emb)] = emb", SEM, "aligned"),
    ("appearance hook drops the embeddings", "src/reidmot/online/appearance.py", "if e is None or len(dets) == 0:",
     "if True:", SEM, "study"),
    ("consecutive-hit streak never reset", TR + "tracker.py", "tracks[:, _STREAK] *= tracks[:, _TSU] == 0", "pass",
     TRK, "min_hits"),
    ("confirmation not permanent", TR + "tracker.py", "t[met, _CONFIRMED] = 1.0", "t[:, _CONFIRMED] = met",
     TRK, "min_hits"),
    ("two_step round 2 assign-then-threshold", TR + "association.py", "second = solve_gated(", "second = solve(",
     TRK, "before_the_assignment"),
    ("emb assign-then-threshold", TR + "association.py", "solve_gated(cost, feasible, config.matcher), aff, thr), aff\n\n    # 3",
     "solve(cost, feasible, config.matcher), aff, thr), aff\n\n    # 3", TRK, "before_the_assignment"),
    ("gated solver: infeasible cost too small", TR + "association.py", "big = (hi - lo + 1.0) * (min(sub.shape) + 1)",
     "big = hi - lo + 0.01", TRK, "most_feasible"),
    # solve_gated's greedy matcher is _greedy_pairs with a feasible mask (15d1d31): the mask ignored
    ("gated greedy visits infeasible pairs", TR + "association.py",
     "visit = np.ones(flat.shape, dtype=bool) if feasible is None else np.asarray(feasible, dtype=bool).ravel()",
     "visit = np.ones(flat.shape, dtype=bool)", TRK, "solve_gated_greedy"),
    ("geometry_gating option ignored", TR + "association.py", 'if config.geometry_gating == "before":', "if False:",
     TRK, "geometry_gating"),
    ("wsum geometric gate ignored", TR + "association.py", "np.where(has_sim, (aff >= geo_gate) & may_recover,",
     "np.where(has_sim, may_recover,", TRK, "wsum"),
    ("wsum appearance gate ignored", TR + "association.py", "feasible &= ~has_sim | (sim >= config.wsum_emb_gate)",
     "pass", TRK, "wsum"),
    ("recovery_update=reinit not applied", TR + "tracker.py", 'if cfg.recovery_update == "reinit" and',
     "if False and", TRK, "recovery"),
    ("recovery_tracks ignored", TR + "tracker.py", "            recoverable = tracks[:, _CONFIRMED] > 0",
     "            recoverable = None", TRK, "recovery"),
    # ---------------------------------------------------------------- issue 22
    ("results folder lock is a no-op", "src/reidmot/data/lock.py",
     "_HELD[key] = (_acquire(path, out, command or _command_line()), me, 1)",
     "_HELD[key] = (os.open(os.devnull, os.O_RDONLY), me, 1)", "tests/test_results_lock.py", "refused_at_once"),
    ("an untracked evaluation class is scored", "src/reidmot/online/run.py",
     "    check_eval_classes(classes, tracked, f\"{out / 'config.yaml'}\")", "    pass",
     "tests/test_eval_keeps_results.py", "untracked"),
    ("an evaluation of some classes overwrites metrics.json", "src/reidmot/online/run.py",
     "        name = f\"{name}-{'-'.join(classes)}\"", "        pass", "tests/test_eval_keeps_results.py", "beside"),
    ("calibrate counts a folder's crops twice", "src/reidmot/reid/calibration.py",
     "train = [s for s in split.train if str(Path(s.path).resolve()) not in seen]", "train = list(split.train)",
     "tests/test_reid_calibrate_layouts.py", "agree"),
    ("detection yaw not wrapped", "src/reidmot/data/detections.py", "            r[1][3] = v", "            pass",
     "tests/test_yaw_input.py", "detection_yaw"),
    ("calibrations read only when their sequence is reached", "src/reidmot/online/run.py",
     "            read_calibration(s.calib_path, required=calib_keys)", "            pass",
     "tests/test_calibration_checked_first.py", "p2"),
    ("corrupt bag errors not caught", "src/reidmot/ros/bag.py", "    return (isinstance(err, (sqlite3.Error",
     "    return False and (isinstance(err, (sqlite3.Error", "tests/test_bag_corrupt.py", "damaged"),
    ("ONNX backend swaps two box channels", "src/reidmot/detection/runtime.py",
     "return tuple(torch.from_numpy(np.asarray(o)) for o in outs)",
     "return tuple(torch.from_numpy(np.asarray(o)[..., [1, 0, 2, 3, 4, 5, 6]] if np.asarray(o).shape[-1] == 7 "
     "else np.asarray(o)) for o in outs)", "tests/test_detection_runtime.py", "same_detections"),
]]

#: the few mutants the test suite runs (tests/test_mutants.py): quick tests, one per area
FAST = ("gated greedy visits infeasible pairs",)


def stale_reason(m: Mutant, root: Path = ROOT) -> str | None:
    """Why mutation ``m`` no longer applies to the sources under ``root`` (``None``: it applies)."""
    p = root / m.file
    if not p.is_file():
        return f"{m.file} does not exist"
    n = p.read_text().count(m.old)
    if n != 1:
        return f"its source text is in {m.file} {n} times, not once: {m.old.splitlines()[0][:80]!r}"
    if not (root / m.tests).is_file():
        return f"its test file {m.tests} does not exist"
    return None


def _copy_sources(dest: Path) -> Path:
    shutil.copytree(ROOT / "src", dest / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    return dest / "src"


def run_mutant(m: Mutant, copy: Path) -> tuple[str, str]:
    """``(outcome, detail)`` of one mutation applied to the source copy ``copy`` (``<tmp>/src``), restored after."""
    reason = stale_reason(m)
    if reason is not None:
        return "STALE", reason
    target = copy.parent / m.file
    original = target.read_text()
    target.write_text(original.replace(m.old, m.new))
    try:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(copy), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
        cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:warnings", "-p", "no:cacheprovider", "-p",
               "no:xdist", m.tests, "-k", m.expr]
        r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    finally:
        target.write_text(original)
    tail = (r.stdout + r.stderr).strip().splitlines()[-1:] or [""]
    if r.returncode == 1:
        return "KILLED", tail[0]
    if r.returncode == 0:
        return "SURVIVED", tail[0]
    if r.returncode == 5:
        return "NO TESTS", f"-k {m.expr!r} selects no test in {m.tests}"
    return "ERROR", f"pytest exit {r.returncode}: {' | '.join((r.stdout + r.stderr).strip().splitlines()[-3:])}"


def check_copy_is_imported(copy: Path) -> None:
    """The tests must import ``reidmot`` from the mutated copy, not from the installed package."""
    env = dict(os.environ, PYTHONPATH=str(copy))
    r = subprocess.run([sys.executable, "-c", "import reidmot; print(reidmot.__file__)"], capture_output=True,
                       text=True, env=env, cwd=ROOT)
    where = Path(r.stdout.strip()).resolve() if r.returncode == 0 else None
    if where is None or copy.resolve() not in where.parents:
        raise RuntimeError(f"reidmot is imported from {where or r.stderr.strip()}, not from the copy {copy}: "
                           "the mutations would not be tested")


def check(mutants: list[Mutant], log=print) -> dict[str, tuple[str, str]]:
    """Run ``mutants`` one at a time on a private copy of ``src/``; ``{name: (outcome, detail)}``."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="reidmot-mutants-") as tmp:
        copy = _copy_sources(Path(tmp))
        check_copy_is_imported(copy)
        for m in mutants:
            outcome, detail = run_mutant(m, copy)
            out[m.name] = (outcome, detail)
            log(f"{outcome:<9} {m.name}" + ("" if outcome == "KILLED" else f": {detail}"))
    return out


def main(only: list[str]) -> int:
    chosen = [m for m in MUTANTS if not only or any(o in m.name for o in only)]
    if not chosen:
        print(f"no mutation matches {only}", file=sys.stderr)
        return 1
    results = check(chosen, log=lambda s: print(s, flush=True))
    bad = [n for n, (o, _) in results.items() if o != "KILLED"]
    print(f"{len(results) - len(bad)} of {len(results)} mutants killed"
          + (f"; not killed: {', '.join(bad)}" if bad else ""))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
