"""requirements.lock is what a fresh machine installs (make demo / make test / CI): it must pin every dependency
pyproject.toml declares for the extras `make test` installs, at a version inside pyproject's range, and the venv
the suite runs in must hold exactly those versions (a package installed by hand, or a dependency added to
pyproject.toml without `make lock`, would make CI differ from a fresh machine)."""

import os
import re
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
# `make lock` (scripts/refresh_lock.sh) runs the suite in its throw-away venv against the candidate lock it froze
# from that venv: REIDMOT_LOCK names the candidate, and the venv check below then applies to that venv.
LOCK = Path(os.environ.get("REIDMOT_LOCK", ROOT / "requirements.lock"))
EXTRAS = ("reid", "dev", "bag", "viz", "ros", "study", "openvino", "lidar")  # what `make test` installs (Makefile, .full-stamp)
BOOTSTRAP = {"pip", "setuptools", "wheel"}  # put there by `python -m venv` / pip itself; pip freeze leaves them out


def read_lock(path: Path = LOCK) -> dict[str, Version]:
    """``name==version`` lines of a pip constraints file, keyed by canonical name; comments and blanks skipped."""
    pins = {}
    for number, line in enumerate(path.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;]+)", line)
        assert m, f"{path.name}:{number}: not a 'name==version' pin: {line!r}"
        pins[canonicalize_name(m.group(1))] = Version(m.group(2))
    return pins


def declared_requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for extra in EXTRAS:
        reqs += [Requirement(r) for r in project["optional-dependencies"][extra]]
    return [r for r in reqs if canonicalize_name(r.name) != "reidmot"]  # self-references such as reidmot[bag]


def test_lock_pins_every_declared_dependency_inside_its_range():
    pins = read_lock()
    problems = []
    for req in declared_requirements():
        version = pins.get(canonicalize_name(req.name))
        if version is None:
            problems.append(f"{req.name}: declared in pyproject.toml, not pinned in requirements.lock (run make lock)")
        elif not req.specifier.contains(version, prereleases=True):
            problems.append(f"{req.name}: lock pins {version}, outside pyproject's range {req.specifier}")
    assert not problems, "\n".join(problems)


def test_the_running_venv_holds_the_locked_versions():
    if "REIDMOT_LOCK" not in os.environ and Path(sys.prefix).resolve() != (ROOT / ".venv").resolve():
        pytest.skip("not running from the project's .venv (make test builds it from the lock)")
    pins = read_lock()
    installed = {canonicalize_name(d.metadata["Name"]): Version(d.version) for d in metadata.distributions()}
    installed.pop("reidmot", None)
    differing = sorted(f"{name}: lock {pins[name]}, installed {v}" for name, v in installed.items()
                       if name in pins and pins[name] != v)
    unlocked = sorted(f"{name}=={v}" for name, v in installed.items() if name not in pins and name not in BOOTSTRAP)
    assert not differing, "installed versions differ from requirements.lock:\n" + "\n".join(differing)
    assert not unlocked, ("installed but not in requirements.lock (installed by hand? run make lock):\n"
                          + "\n".join(unlocked))


def test_read_lock_rejects_a_line_that_is_not_a_pin(tmp_path):
    bad = tmp_path / "requirements.lock"
    bad.write_text("# header\nnumpy==2.4.6\nscipy>=1.10\n")
    with pytest.raises(AssertionError, match=r"requirements.lock:3: not a 'name==version' pin"):
        read_lock(bad)
