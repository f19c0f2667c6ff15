"""The committed lock agrees with setup.cfg and pyproject.toml: every requirement pinned, every pin inside its range."""

from __future__ import annotations

import configparser
import re
from pathlib import Path

import pytest
import tomllib
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements-lock.txt"
# The platform the lock is written for: markers are evaluated as on CPython 3.11, x86_64 Linux
LOCK_ENVIRONMENT = {
    **default_environment(),
    "python_version": "3.11",
    "python_full_version": "3.11.7",
    "platform_machine": "x86_64",
    "sys_platform": "linux",
    "platform_system": "Linux",
    "os_name": "posix",
    "implementation_name": "cpython",
    "platform_python_implementation": "CPython",
}
_PIN = re.compile(r"^(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)==(?P<version>[^\s;#]+)$")


def read_lock(text: str) -> dict[str, Version]:
    """Parse a lock of ``name==version`` lines (comments and blank lines aside) into canonical name -> version.

    :param text: the lock file's text
    :return: the pins
    :raises ValueError: a line that is not an exact pin, or a package pinned twice
    """
    pins: dict[str, Version] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        match = _PIN.match(line)
        if match is None:
            raise ValueError(f"lock line {number} is not an exact pin 'name==version': {raw!r}")
        name = canonicalize_name(match["name"])
        if name in pins:
            raise ValueError(f"lock line {number} pins {name} a second time")
        pins[name] = Version(match["version"])
    return pins


def declared_requirements(root: Path) -> dict[str, list[Requirement]]:
    """Every requirement the project declares, by where it is declared.

    :param root: the project folder (setup.cfg and pyproject.toml)
    :return: ``install_requires``, each extra as ``extra:<name>``, and ``build-system``
    """
    cfg = configparser.ConfigParser()
    cfg.read(root / "setup.cfg")

    def parse(block: str) -> list[Requirement]:
        return [Requirement(line.strip()) for line in block.splitlines() if line.strip() and not line.strip().startswith("#")]

    declared = {"install_requires": parse(cfg["options"]["install_requires"])}
    for extra, block in cfg["options.extras_require"].items():
        declared[f"extra:{extra}"] = parse(block)
    build = tomllib.loads((root / "pyproject.toml").read_text())["build-system"]["requires"]
    declared["build-system"] = [Requirement(r) for r in build]
    return declared


def lock_disagreements(root: Path, lock_text: str) -> list[str]:
    """What keeps the lock from installing the declared requirements exactly: one line per problem.

    :param root: the project folder
    :param lock_text: the lock's text
    :return: the problems; empty when the lock agrees
    """
    pins = read_lock(lock_text)
    problems = [] if "pip" in pins else ["pip itself is not pinned"]
    for where, requirements in declared_requirements(root).items():
        for req in requirements:
            if req.marker is not None and not req.marker.evaluate({**LOCK_ENVIRONMENT, "extra": ""}):
                continue  # not for the lock's platform
            name = canonicalize_name(req.name)
            if name not in pins:
                problems.append(f"{where}: {req} is not pinned in the lock")
            elif not req.specifier.contains(pins[name], prereleases=True):
                problems.append(f"{where}: {req} is not met by the lock's {name}=={pins[name]}")
    return problems


def test_lock_pins_every_declared_requirement_inside_its_range() -> None:
    assert LOCK.exists(), "requirements-lock.txt is missing: run make lock"
    assert lock_disagreements(ROOT, LOCK.read_text()) == []


def test_lock_pins_the_cpu_torch_the_makefile_installs() -> None:
    (torch,) = re.findall(r"^TORCH := torch==(\S+)$", (ROOT / "Makefile").read_text(), flags=re.MULTILINE)
    locked = read_lock(LOCK.read_text())["torch"]
    assert (locked.public, locked.local) == (torch, "cpu")  # the local CPU wheel, not a CUDA build


def _write_project(root: Path, install_requires: str, extras: str = "tests =\n    pytest>=8\n") -> Path:
    (root / "setup.cfg").write_text(
        f"[options]\ninstall_requires =\n    {install_requires}\n\n[options.extras_require]\n"
        + "\n".join(f"    {line}" if i else line for i, line in enumerate(extras.splitlines()))
        + "\n"
    )
    (root / "pyproject.toml").write_text('[build-system]\nrequires = ["setuptools>=70.1"]\n')
    return root


@pytest.mark.parametrize(
    "lock, expected",
    [
        ("pip==26.3.1\nsetuptools==84.2.1\nnumpy==2.4.6\npytest==9.2.0\n", []),
        ("pip==26.3.1\nsetuptools==84.2.1\nnumpy==1.20.0\npytest==9.2.0\n", ["install_requires: numpy>=1.24"]),
        ("pip==26.3.1\nsetuptools==84.2.1\npytest==9.2.0\n", ["install_requires: numpy>=1.24 is not pinned"]),
        ("pip==26.3.1\nsetuptools==69.0.0\nnumpy==2.4.6\npytest==9.2.0\n", ["build-system: setuptools>=70.1"]),
        ("pip==26.3.1\nsetuptools==84.2.1\nnumpy==2.4.6\npytest==7.0\n", ["extra:tests: pytest>=8"]),
        ("setuptools==84.2.1\nnumpy==2.4.6\npytest==9.2.0\n", ["pip itself is not pinned"]),
    ],
)
def test_a_wrong_pin_is_reported(tmp_path: Path, lock: str, expected: list[str]) -> None:
    problems = lock_disagreements(_write_project(tmp_path, "numpy>=1.24"), lock)
    assert len(problems) == len(expected)
    for problem, start in zip(problems, expected):
        assert problem.startswith(start), problem


def test_a_marker_for_another_platform_needs_no_pin(tmp_path: Path) -> None:
    root = _write_project(tmp_path, "pywin32>=300; sys_platform == 'win32'")
    assert lock_disagreements(root, "pip==26.3.1\nsetuptools==84.2.1\npytest==9.2.0\n") == []


@pytest.mark.parametrize("line", ["numpy>=2", "numpy", "-e .", "numpy==2.4.6 ; python_version < '3.9'"])
def test_a_line_that_is_not_an_exact_pin_is_refused(line: str) -> None:
    with pytest.raises(ValueError, match="line 2 is not an exact pin"):
        read_lock(f"# header\n{line}\n")


def test_a_package_pinned_twice_is_refused() -> None:
    with pytest.raises(ValueError, match="pins numpy a second time"):
        read_lock("numpy==2.4.6\nNumPy==2.4.5\n")
