"""The README's promises that a fresh clone can check: its two commands, and examples that run from the
clone alone (no path outside the repository, every shipped file they name present)."""

import os
import re
import shlex
import shutil
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text(encoding="utf-8")


def _bash_blocks(text):
    return re.findall(r"```bash\n(.*?)```", text, flags=re.S)


def _commands(block):
    return [line.split("  #")[0].strip() for line in block.splitlines()
            if line.strip() and not line.lstrip().startswith("#")]


def test_readme_begins_with_the_two_commands_and_ci_runs_the_second():
    first = _commands(_bash_blocks(README)[0])
    assert len(first) == 2, first
    assert "lsdem study" in first[0] and "pip install -e ." in first[0]
    assert "python -m pytest" in first[1] and "scripts/setup-engines" in first[1]
    ci = (REPO / ".ci" / "run").read_text(encoding="utf-8")
    assert first[1] in ci.splitlines(), "the README's test command must stand in .ci/run verbatim"


def test_readme_examples_name_only_files_of_the_clone():
    for block in _bash_blocks(README):
        for command in _commands(block):
            for token in shlex.split(command, comments=True):
                assert not token.startswith("../"), f"README example names a path outside the clone: {command}"
                if re.match(r"^(cases|scripts|bench|tests)/", token):
                    assert (REPO / token).exists(), f"README example names {token}, which the clone lacks: {command}"


def _path_with(tmp_path, names):
    """A PATH of one folder: empty executables of the given names (the script only asks whether the
    engines are on PATH; what they do is the engine tests' business) and links to the few tools the
    script runs besides apt-get, so that apt-get and the real engines are not on it."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name in names:
        (bin_dir / name).write_text("#!/bin/sh\nexit 0\n")
        (bin_dir / name).chmod(0o755)
    for tool in ("id", "dpkg-query"):
        found = shutil.which(tool)
        if found:
            (bin_dir / tool).symlink_to(found)
    return str(bin_dir)


SCRIPT = REPO / "scripts" / "setup-engines"


def test_setup_engines_is_a_no_op_when_the_engines_are_present(tmp_path):
    assert os.access(SCRIPT, os.X_OK)
    done = subprocess.run([shutil.which("bash"), str(SCRIPT)], capture_output=True, text=True, timeout=60,
                          env={"PATH": _path_with(tmp_path, ["liggghts", "yade"])})
    assert done.returncode == 0, done.stderr
    assert "are installed" in done.stderr and "installing" not in done.stderr


def test_setup_engines_names_what_is_missing_where_it_cannot_install(tmp_path):
    done = subprocess.run([shutil.which("bash"), str(SCRIPT)], capture_output=True, text=True, timeout=60,
                          env={"PATH": _path_with(tmp_path, ["yade"])})
    assert done.returncode == 1
    assert "liggghts" in done.stderr and "yade" not in done.stderr.replace("YADE", "")
