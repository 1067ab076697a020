"""The distribution's metadata: one version, typed packages, extras without repeats, installable entry points,
and the env-only install of the README."""

import ast
import importlib
import re
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

import playground_env
import sb3_imagine

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
AGENT_STACK = {"torch", "stable-baselines3", "tqdm", "rich"}


def name_of(requirement: str) -> str:
    return re.split(r"[\[<>=!~; ]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def test_one_version():
    assert PROJECT["version"] == playground_env.__version__ == sb3_imagine.__version__


def test_both_packages_are_typed_and_ship_their_data():
    package_data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    for package in ("playground_env", "sb3_imagine"):
        assert (ROOT / package / "py.typed").exists() and "py.typed" in package_data[package]
    assert "hyperparams/*.yml" in package_data["sb3_imagine"] and (ROOT / "sb3_imagine/hyperparams/imagine_ddpg.yml").exists()


def test_extras_repeat_nothing_and_tests_include_the_others():
    extras = PROJECT["optional-dependencies"]
    tests = extras["tests"]
    included = {
        name
        for requirement in tests
        if name_of(requirement) == "sb3-imagine"
        for name in re.findall(r"\w+", requirement.split("[")[1])
    }
    assert included == {"render", "examples", "zoo", "docs"}
    names = [name_of(r) for extra in extras.values() for r in extra if name_of(r) != "sb3-imagine"]
    core = [name_of(r) for r in PROJECT["dependencies"]]
    assert len(names) == len(set(names)) and not set(names) & set(core)
    assert extras["ray"] == ["ray>=2.9"]  # core Ray: run_experiments.py uses ray.init, ray.remote and ray.get only


def test_classifiers_name_every_supported_python():
    versions = sorted(
        c.rsplit(" ", 1)[1] for c in PROJECT["classifiers"] if re.fullmatch(r"Programming Language :: Python :: 3\.\d+", c)
    )
    assert versions[0] == PROJECT["requires-python"].removeprefix(">=") and "Typing :: Typed" in PROJECT["classifiers"]


def test_entry_points_resolve():
    for target in PROJECT["scripts"].values():
        module, function = target.split(":")
        assert callable(getattr(importlib.import_module(module), function))


def test_the_readme_env_only_install_names_the_envs_requirements():
    readme = (ROOT / "README.md").read_text()
    line = next(
        line for line in readme.splitlines() if line.startswith("pip install") and "playground_env's requirements" in line
    )
    named = sorted(name_of(token.strip('"')) for token in line.split("#")[0].split()[2:])
    assert named == sorted(name_of(r) for r in PROJECT["dependencies"] if name_of(r) not in AGENT_STACK)


@pytest.mark.slow
def test_env_only_install_in_a_fresh_venv(tmp_path):
    """The README's env-only install, for real: pip, then the env snippet, with no torch anywhere."""
    venv.create(tmp_path / "venv", with_pip=True)
    python = str(tmp_path / "venv" / "bin" / "python")
    env_requirements = [r for r in PROJECT["dependencies"] if name_of(r) not in AGENT_STACK]
    for command in (
        [python, "-m", "pip", "install", "-q", *env_requirements],
        [python, "-m", "pip", "install", "-q", "--no-deps", str(ROOT)],
    ):
        installed = subprocess.run(command, capture_output=True, text=True, timeout=900)
        assert installed.returncode == 0, installed.stderr[-3000:]
    code = (
        "import importlib.util, gymnasium as gym, playground_env\n"
        "env = gym.make('Playground-v1')\n"
        "env.reset(seed=0, options={'goal': 'grow any animal'})\n"
        "for _ in range(50): info = env.step(env.action_space.sample())[-1]\n"
        "assert importlib.util.find_spec('torch') is None and isinstance(info['descriptions'], list)\n"
        "print(playground_env.__version__)"
    )
    result = subprocess.run([python, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip() == PROJECT["version"]


def sibling_imports() -> list[tuple[str, str, str]]:
    """(file, module, name) of every ``from <package>.<module> import name`` in the repository's Python files."""
    found = []
    for folder in ("playground_env", "sb3_imagine", "tests", "examples", "scripts", "benchmarks"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and node.module and "." in node.module:
                    package = node.module.split(".")[0]
                    if package in ("playground_env", "sb3_imagine"):
                        found += [(str(path.relative_to(ROOT)), node.module, alias.name) for alias in node.names]
    return found


def test_names_are_imported_from_the_module_that_defines_them():
    """One owner per name: only a package's __init__ re-exports (``from sb3_imagine.callbacks import RewardMemory`` fails)."""
    elsewhere = []
    for file, module_name, name in sibling_imports():
        module_path = ROOT / module_name.replace(".", "/")
        if module_path.is_dir():
            continue  # a subpackage: its __init__ re-exports
        tree = ast.parse(module_path.with_suffix(".py").read_text())
        defined = {n.name for n in tree.body if isinstance(n, ast.FunctionDef | ast.ClassDef)}
        for node in tree.body:
            targets = (
                node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
            )
            defined |= {t.id for t in targets if isinstance(t, ast.Name)}
        if name not in defined:
            elsewhere.append(f"{file}: {name} from {module_name}")
    assert elsewhere == []


def imported_packages(path: Path) -> set[str]:
    """The top-level packages a Python file imports (``import a.b`` and ``from a.b import c``: ``a``)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
    return found


def test_the_agent_never_imports_the_env():
    """``sb3_imagine`` reads the env through the env object it is given (docs/architecture.md); only the training
    script's settings, ``run_settings``, read the env's defaults, and ``import sb3_imagine`` does not load them."""
    importing = sorted(
        str(path.relative_to(ROOT))
        for path in (ROOT / "sb3_imagine").rglob("*.py")
        if "playground_env" in imported_packages(path)
    )
    assert importing == ["sb3_imagine/run_settings.py"]
    code = "import sys, sb3_imagine; assert not [m for m in sys.modules if m.split('.')[0] == 'playground_env']"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_make_setup_says_what_it_installs_before_each_long_quiet_install(tmp_path):
    dry_run = subprocess.run(["make", "-n", "setup", f"VENV={tmp_path / 'venv'}"], cwd=ROOT, capture_output=True, text=True)
    lines = dry_run.stdout.splitlines()
    installs = [index for index, line in enumerate(lines) if "pip install -q" in line and "--upgrade" not in line]
    assert len(installs) == 2, lines
    assert all(lines[index - 1].startswith("echo ") for index in installs), lines
