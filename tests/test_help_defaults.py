"""Help texts state each default once (ArgumentDefaultsHelpFormatter adds it; a hand-written one doubled it)."""

from __future__ import annotations

import re

import pytest

from reidmot.cli import main


@pytest.mark.parametrize("command", [["bag", "from-kitti"], ["bag", "run"]])
def test_no_default_is_stated_twice(command, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "300")
    with pytest.raises(SystemExit) as exc:
        main([*command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--storage" in out or "--bag" in out
    assert not re.search(r"\(default: [^)]*\)\s*\(default:", out), out
