"""Issue 14: the README's first hour. The robot-loop snippet runs as written (on the real calibration and
detections in the shared data); every folder its commands write into is ignored by git; no shell trap."""

from __future__ import annotations

import re
import shlex
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def _robot_loop() -> str:
    section = README.split("## Use it from a robot loop", 1)[1]
    return re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)


@pytest.mark.shared
def test_robot_loop_snippet_runs_as_written(shared_data, capsys):
    code = _robot_loop().replace("../shared/data", str(shared_data))
    assert "read_calibration(" in code and "score_scale" in code
    exec(compile(code, "README.md (robot loop)", "exec"), {})
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) > 50  # default reports tracks on the real detections (scores are logits)
    assert all(ln.split()[2] in ("confirmed", "coasting", "tentative") for ln in lines)


def test_robot_loop_snippet_explains_what_a_robot_needs():
    section = README.split("## Use it from a robot loop", 1)[1].split("\n## ", 1)[0]
    for needle in ("P2", "metres per frame", "logit", "probability", "drops", "box2d"):
        assert needle in section, needle


def _written_paths() -> list[str]:
    out = []
    for block in _blocks("bash"):
        text = block.replace("\\\n", " ")
        for line in text.splitlines():
            line = line.split("#", 1)[0]
            try:
                tok = shlex.split(line)
            except ValueError:
                continue
            if not tok or tok[0] != "reidmot":
                continue
            for flag in ("--out", "--reid-crops", "--onnx", "--output"):
                if flag in tok:
                    out.append(tok[tok.index(flag) + 1])
    return out


def test_readme_outputs_are_ignored_by_git():
    if subprocess.run(["git", "rev-parse"], cwd=ROOT, capture_output=True).returncode != 0:
        pytest.skip("not a git checkout")
    paths = [p for p in _written_paths() if "$" not in p]
    assert len(paths) >= 8
    for p in paths:
        probe = (ROOT / p / "x.txt") if not p.endswith(".onnx") else ROOT / p
        res = subprocess.run(["git", "check-ignore", "-q", str(probe.relative_to(ROOT))], cwd=ROOT)
        assert res.returncode == 0, f"{p} (written by a README command) is not ignored by .gitignore"


def test_readme_commands_have_no_shell_traps():
    for block in _blocks("bash"):
        body = block.replace("\\\n", " ")
        for line in body.splitlines():
            code = line.split("#", 1)[0]
            unquoted = re.sub(r"'[^']*'|\"[^\"]*\"", "", code)
            assert ">" not in unquoted and "<" not in unquoted, line  # an unquoted -> redirects into a file
        if "reidmot " in body:
            assert body.lstrip().startswith(". .venv/bin/activate"), body.splitlines()[0]
