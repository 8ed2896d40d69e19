"""Issue 14: ``reidmot --help`` builds its parser without torch (or SciPy), every option has help text, and
without torch the commands that need it say how to install the extra."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from reidmot.cli import build_parser

BLOCK_TORCH = """
import sys
for name in ("torch", "torchvision", "onnxruntime", "onnx"):
    sys.modules[name] = None  # any import of these now fails
"""


def _python(code: str, timeout: int = 120):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout)


def test_building_the_parser_imports_no_torch():
    res = _python("import sys\nfrom reidmot.cli import build_parser\nbuild_parser()\n"
                  "print(sorted(m for m in ('torch', 'torchvision', 'scipy', 'trackeval', 'matplotlib') "
                  "if m in sys.modules))")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"


def _actions(parser, path=("reidmot",)):
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sp in a.choices.items():
                yield from _actions(sp, (*path, name))
        elif not isinstance(a, argparse._HelpAction | argparse._VersionAction):
            yield path, a


def test_every_option_has_help_text():
    missing = [f"{' '.join(path)} {'/'.join(a.option_strings) or a.dest}" for path, a in _actions(build_parser())
               if not a.help]
    assert missing == []


def test_demo_scenario_lists_its_choices_and_run_lists_color_histogram(capsys):
    from reidmot.sim.scenarios import SCENARIOS

    with pytest.raises(SystemExit):
        build_parser().parse_args(["demo", "--help"])
    out = capsys.readouterr().out
    assert "{" + ",".join(SCENARIOS) + "}" in out
    with pytest.raises(SystemExit):
        build_parser().parse_args(["run", "--help"])
    assert "color_histogram" in capsys.readouterr().out


def test_names_for_the_parser_match_the_models():
    pytest.importorskip("torch")
    from reidmot.reid import models, names, training

    assert names.MODEL_NAMES == models.MODEL_NAMES
    assert names.EMBEDDING_DIMS == models.EMBEDDING_DIMS
    assert names.TRAIN_PRESETS == tuple(training.PRESETS)


@pytest.mark.parametrize("argv", [
    ["reid", "eval", "--model", "osnet_x0_25", "--data", "x"],
    ["reid"],
    ["run", "--kitti-root", "K", "--detections", "D", "--out", "O", "--assoc", "two_step",
     "--reid-model", "osnet_x0_25"],
])
def test_without_torch_commands_say_how_to_install(argv):
    res = _python(BLOCK_TORCH + f"from reidmot.cli import main\nsys.exit(main({argv!r}))")
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr and "usage:" not in res.stderr
    assert "needs 'torch'" in res.stderr and "pip install -e '.[reid]'" in res.stderr
