"""The README's Python snippets run, with small budgets, on the install each one names."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
# Budgets shrunk for the test: (the README's text, what runs instead).
BUDGETS = [("model.learn(5_000_000,", "model.learn(600,")]  # one round of updates: 6 envs x 100 steps
# The env-only install: these packages are absent (playground_env must not need them).
NO_AGENT_STACK = """
import importlib.abc, sys

class EnvOnlyInstall(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "stable_baselines3", "sb3_imagine", "tqdm", "rich"):
            raise ModuleNotFoundError(f"No module named {name!r} (env-only install)")
        return None

sys.meta_path.insert(0, EnvOnlyInstall())
"""


def snippets() -> list[tuple[str, str]]:
    """(the line before the block, the code) of every ```python block."""
    return [(match.group(1), match.group(2)) for match in re.finditer(r"([^\n]*)\n+```python\n(.*?)```", README, re.S)]


def shrunk(code: str) -> str:
    for text, small in BUDGETS:
        code = code.replace(text, small)
    return code


def run(code: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd=cwd, env=env)


def test_every_snippet_names_its_install_and_every_budget_is_found():
    found = snippets()
    assert len(found) >= 2
    for before, _ in found:
        assert before.startswith("With ") and "install" in before, before
    assert all(any(text in code for _, code in found) for text, _ in BUDGETS)


@pytest.mark.parametrize("index", range(len(snippets())), ids=lambda index: f"snippet{index}")
def test_readme_snippet_runs(index, tmp_path):
    before, code = snippets()[index]
    prelude = NO_AGENT_STACK if "env-only install" in before else ""
    result = run(prelude + shrunk(code), tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]


def test_importing_the_env_imports_no_torch():
    code = (
        "import sys, playground_env; assert not [m for m in sys.modules if m.split('.')[0] in ('torch', 'stable_baselines3')]"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
