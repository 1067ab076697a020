"""The README's Python snippets and its commands of the zoo, watch.py and evaluate.py run as written, with small
budgets, on the install each one names, on a machine without a display."""

import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
# Budgets shrunk for the test: (the README's text, what runs instead).
BUDGETS = [("model.learn(75_000,", "model.learn(600,")]  # one round of updates: 6 envs x 100 steps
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


def test_a_snippet_trains_as_written_in_minutes():
    # make demo's 1,500 episodes (6 envs x 50 steps each) take about 13 CPU-minutes on AVX2 (docs/benchmarks.md).
    code = re.sub(r"#.*", "", "\n".join(code for _, code in snippets()))  # the paper's budget, in a comment, aside
    budgets = [int(steps.replace("_", "")) for steps in re.findall(r"\.learn\(([\d_]+),", code)]
    assert budgets and max(budgets) <= 1_500 * 50, budgets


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


# The README's commands that run here as written (from a folder that looks like the clone), budgets shrunk.
COMMANDS = ("python -m sb3_imagine.zoo", "python examples/watch.py", "python examples/evaluate.py")
COMMAND_BUDGETS = [
    ("-n 150000", "-n 600 -params n_envs:2 batch_size:32 gradient_steps:2 buffer_size:5000"),  # one round of updates
    ("-n 1000", "-n 300"),  # 6 episodes
    ("--episodes 30", "--episodes 1"),
    ("evaluate.py runs/demo/model.zip", "evaluate.py runs/demo/model.zip --episodes 1"),
    ("evaluate.py pretrained/imagine_2020_release.zip", "evaluate.py pretrained/imagine_2020_release.zip --episodes 1"),
]


def readme_commands() -> list[str]:
    """Every command line of a ```bash block that starts with one of COMMANDS, continuation lines joined."""
    lines = []
    for block in re.findall(r"```bash\n(.*?)```", README, re.S):
        lines += [line.split(" #")[0].strip() for line in block.replace("\\\n", " ").splitlines()]
    return [line for line in lines if line.startswith(COMMANDS)]


def run_command(line: str, cwd: Path, timeout: int = 600) -> subprocess.CompletedProcess:
    for text, small in COMMAND_BUDGETS:
        line = line.replace(text, small)
    # No display: SDL's offscreen driver, the one it picks on a machine without one.
    env = {**os.environ, "OMP_NUM_THREADS": "1", "SDL_VIDEODRIVER": "offscreen"}
    arguments = [sys.executable, *shlex.split(line)[1:]]
    return subprocess.run(arguments, capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env)


@pytest.fixture
def clone(tmp_path: Path) -> Path:
    """A folder laid out as the clone: examples/, scripts/ and pretrained/, and runs/demo/model.zip (the shipped agent
    standing in for the one `make demo` trains)."""
    for name in ("examples", "scripts", "pretrained"):
        (tmp_path / name).symlink_to(ROOT / name)
    (tmp_path / "runs" / "demo").mkdir(parents=True)
    (tmp_path / "runs" / "demo" / "model.zip").symlink_to(ROOT / "pretrained" / "imagine.zip")
    return tmp_path


def test_the_readme_has_the_commands_that_run_here():
    found = readme_commands()
    for expected in ("sb3_imagine.zoo train", "sb3_imagine.zoo enjoy", "watch.py", "watch.py .* --human", "evaluate.py"):
        assert any(re.search(expected, line) for line in found), expected
    assert all(any(text in line for line in found) for text, _ in COMMAND_BUDGETS)


def test_the_zoo_writes_where_git_ignores():
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    # Each zoo command's -f folder, or rl_zoo3's default, logs; and logs, should a user leave -f out.
    zoo = [line for line in readme_commands() if "sb3_imagine.zoo" in line]
    folders = [line.split(" -f ")[1].split()[0] if " -f " in line else "logs" for line in zoo]
    for folder in [*folders, "logs"]:
        ignored = subprocess.run(
            ["git", "check-ignore", "-q", f"{folder}/imagine_ddpg/Playground-v1_1/Playground-v1/config.yml"], cwd=ROOT
        )
        assert ignored.returncode == 0, f"{folder}/ is not git-ignored"


def test_readme_zoo_commands_train_then_enjoy_without_a_display(clone):
    pytest.importorskip("rl_zoo3")
    train, enjoy = [line for line in readme_commands() if "sb3_imagine.zoo" in line]
    result = run_command(train, clone)
    assert result.returncode == 0, result.stderr[-3000:]
    assert (clone / "runs" / "zoo" / "imagine_ddpg" / "Playground-v1_1" / "Playground-v1.zip").exists()
    assert not (clone / "logs").exists()
    start = time.perf_counter()
    result = run_command(enjoy, clone)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.count("Episode Length 50") == 6 and "Success rate:" in result.stdout
    # Held to the env's 10 frames per second, two per step (the env's and enjoy's own render call), 300 steps would
    # take 60 s; without a display nothing is held back.
    assert time.perf_counter() - start < 45 and "no display" in result.stderr


@pytest.mark.parametrize(
    "index",
    [i for i, line in enumerate(readme_commands()) if "sb3_imagine.zoo" not in line],
    ids=lambda i: " ".join(readme_commands()[i].split()[1:4]),
)
def test_readme_command_runs(clone, index):
    line = readme_commands()[index]
    result = run_command(line, clone)
    assert result.returncode == 0, result.stderr[-3000:]
    if "watch.py" in line:
        assert "episode 1:" in result.stdout
        words = shlex.split(line)
        folder = clone / words[words.index("--output-dir") + 1] if "--output-dir" in words else clone
        expected = [] if "--human" in line else [folder / (words[2].replace(" ", "_") + ".gif")]
        assert sorted(clone.rglob("*.gif")) == expected
    else:
        assert re.search(r"^train +191 +\d\.\d\d$", result.stdout, re.M) and "T5" in result.stdout
        assert re.search(r"^test +\d\.\d\d +\d\.\d\d +\d\.\d\d$", result.stdout, re.M)  # R's F1, precision, recall
