"""The README's two newcomer commands, and CI running the same test command."""

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def readme_commands() -> list[str]:
    text = (REPO / "README.md").read_text()
    head = text.split("---", 1)[0]
    return re.findall(r"```bash\n(.+?)\n```", head, flags=re.S)


def test_readme_starts_with_exactly_two_commands():
    cmds = readme_commands()
    assert len(cmds) == 2
    assert all("\n" not in c for c in cmds)
    run, test = cmds
    assert "pip install" in run and "terrain-runner" in run and "--video" in run and "--json" in run
    assert "pip install" in test and "pytest" in test


def test_ci_runs_the_readme_test_command():
    ci = (REPO / ".ci" / "run").read_text()
    assert readme_commands()[1] in ci.splitlines()


def _fake_python(tmp_path: Path, pytest_rc: int) -> dict:
    """A PATH whose python3 builds a 'venv' whose python3 passes pip and exits
    ``pytest_rc`` from pytest, recording what it ran (no network, no install)."""
    import os
    import stat

    bin_ = tmp_path / "bin"
    bin_.mkdir()
    log = tmp_path / "log"
    venv_python = (
        "#!/bin/sh\n"
        f'echo "venv-python $*" >> {log}\n'
        'case "$2" in pip) exit 0;; pytest) exit ' + str(pytest_rc) + ";; esac\n"
        "exit 9\n"
    )
    outer = (
        "#!/bin/sh\n"
        f'echo "outer-python $*" >> {log}\n'
        'if [ "$2" = venv ]; then\n'
        '  mkdir -p "$3/bin"\n'
        f"  cat > \"$3/bin/python3\" <<'X'\n{venv_python}X\n"
        '  chmod +x "$3/bin/python3"\n'
        '  echo "PATH=\\"$3/bin:\\$PATH\\"" > "$3/bin/activate"\n'
        "  exit 0\n"
        "fi\n"
        "exit 8\n"
    )
    (bin_ / "python3").write_text(outer)
    (bin_ / "python3").chmod(stat.S_IRWXU)
    return {**os.environ, "PATH": f"{bin_}:{os.environ['PATH']}", "TMPDIR": str(tmp_path)}


@pytest.mark.parametrize("pytest_rc, ci_rc", [(0, 0), (1, 1), (5, 1)])
def test_ci_runs_in_a_fresh_venv_and_no_tests_is_a_failure(tmp_path, pytest_rc, ci_rc):
    import subprocess

    env = _fake_python(tmp_path, pytest_rc)
    r = subprocess.run([str(REPO / ".ci" / "run")], env=env, capture_output=True, text=True)
    assert r.returncode == ci_rc, r.stderr
    log = (tmp_path / "log").read_text().splitlines()
    assert log[0].startswith("outer-python -m venv ")  # a fresh venv first
    ran = [line for line in log[1:] if not line.endswith("--version")]
    assert ran == ["venv-python -m pip install -q -e .[test]", "venv-python -m pytest -q"]
    assert not list(tmp_path.glob("terrain-runner-ci.*"))  # and it is removed
    if pytest_rc == 5:
        assert "no tests" in r.stderr
