"""Mutation check for the issue-10 tests (docs/association.md): apply one mutation at a time, run the tests
named for it, expect a failure, restore the file. From the repository root:

    python benchmarks/check_mutants_appearance.py [substring of a mutation name ...]
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

TR = "src/reidmot/tracking/"
SEM = "tests/test_appearance_semantics.py"
TRK = "tests/test_tracker.py"
#: (name, file, original text, mutated text, test file, -k expression of the tests that must fail)
MUTANTS = [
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
    ("gated greedy visits infeasible pairs", TR + "association.py", "order = np.flatnonzero(sub_ok.ravel())",
     "order = np.arange(sub_ok.size)", TRK, "solve_gated_greedy"),
    ("geometry_gating option ignored", TR + "association.py", 'if config.geometry_gating == "before":', "if False:",
     TRK, "geometry_gating"),
    ("wsum geometric gate ignored", TR + "association.py", "np.where(has_sim, (aff >= geo_gate) & may_recover,",
     "np.where(has_sim, may_recover,", TRK, "wsum"),
    ("wsum appearance gate ignored", TR + "association.py", "feasible &= ~has_sim | (sim >= config.wsum_emb_gate)",
     "pass", TRK, "wsum"),
    ("recovery_update=reinit not applied", TR + "tracker.py", 'if cfg.recovery_update == "reinit" and',
     "if False and", TRK, "recovery"),
    ("recovery_tracks ignored", TR + "tracker.py",
     'recoverable = tracks[:, _CONFIRMED] > 0 if cfg.recovery_tracks == "confirmed" else None',
     "recoverable = None", TRK, "recovery"),
]


def main(only: list[str]) -> int:
    env = dict(os.environ, PYTHONPATH=str(Path.cwd() / "src"))
    survived = 0
    for name, path, old, new, test_file, expr in MUTANTS:
        if only and not any(o in name for o in only):
            continue
        p = Path(path)
        src = p.read_text()
        assert src.count(old) == 1, (name, old)
        p.write_text(src.replace(old, new))
        try:
            cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:warnings", "-p", "no:cacheprovider",
                   test_file, "-k", expr]
            r = subprocess.run(cmd, capture_output=True, text=True, env=env)
        finally:
            p.write_text(src)
        survived += r.returncode == 0
        print(f"{'KILLED  ' if r.returncode != 0 else 'SURVIVED'} {name}", flush=True)
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
