"""One command-line vocabulary across examples/, scripts/ and benchmarks/: help on every flag, the same names everywhere,
and no command of the README, RESULTS.md, the docs' benchmark and defaults pages or the Makefile with a flag its script
does not have."""

import ast
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted([*ROOT.glob("examples/*.py"), *ROOT.glob("scripts/*.py"), *ROOT.glob("benchmarks/*.py")])
# One name per idea: the left-hand names were renamed to the right-hand ones and must not come back.
RENAMED = {"--threads": "--torch-threads", "--output": "--output-dir", "--n-episodes": "--total-episodes"}
RENAMED["--n-eval-episodes"] = "--eval-episodes"
RENAMED["--repeats"] = "--n-repeats"


def args_fields(tree: ast.Module, name: str = "Args") -> list[tuple[str, bool, bool]]:
    """(flag, has a help string, is a bool) of each field of a tyro ``Args`` dataclass, and of the groups it nests with
    ``OmitArgPrefixes``: defined in the script, or imported from a module of the package (``sb3_imagine.run_settings``,
    ``RewardFitConfig``). A field's help is the string below it, or a ``:param:`` line of its class docstring."""
    classes = {node.name: node for node in ast.walk(tree) if isinstance(node, ast.ClassDef)}
    if name not in classes:
        source = imported_source(tree, name)
        return [] if source is None else args_fields(source, name)
    docstring = ast.get_docstring(classes[name]) or ""
    fields = []
    body = classes[name].body
    for index, item in enumerate(body):
        if isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
            annotation = ast.unparse(item.annotation)
            group = re.fullmatch(r"tyro\.conf\.OmitArgPrefixes\[(\w+)\]", annotation)
            if group:
                fields += args_fields(tree, group.group(1))
                continue
            following = body[index + 1] if index + 1 < len(body) else None
            documented = isinstance(following, ast.Expr) and isinstance(following.value, ast.Constant)
            documented = documented or f":param {item.target.id}:" in docstring
            flag = item.target.id if "Positional" in annotation else "--" + item.target.id.replace("_", "-")
            fields.append((flag, documented, annotation == "bool"))
    return fields


def imported_source(tree: ast.Module, name: str) -> ast.Module | None:
    """The parsed module of the package that a script imports ``name`` from (None: not imported, or not the package's)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and name in [alias.name for alias in node.names]:
            path = ROOT / (node.module.replace(".", "/") + ".py")
            return ast.parse(path.read_text()) if path.exists() else None
    return None


def argparse_flags(tree: ast.Module) -> list[tuple[str, bool, bool]]:
    """(flag, has help=, is a store_true) of each ``add_argument`` call."""
    flags = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "add_argument":
            keywords = {keyword.arg: keyword.value for keyword in node.keywords}
            names = [arg.value for arg in node.args if isinstance(arg, ast.Constant)]
            store_true = isinstance(keywords.get("action"), ast.Constant) and keywords["action"].value == "store_true"
            flags += [(name, "help" in keywords, store_true) for name in names]
    return flags


def script_flags(path: Path) -> list[tuple[str, bool, bool]]:
    tree = ast.parse(path.read_text())
    return args_fields(tree) + argparse_flags(tree)


def accepted(path: Path) -> set[str]:
    """Every flag the script's command line takes (tyro's --no-X for booleans included)."""
    flags = {"--help", "-h"}
    for flag, _, is_bool in script_flags(path):
        flags.add(flag)
        if is_bool and path.parent.name in ("examples", "scripts"):
            flags.add("--no-" + flag[2:])
    return flags


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda path: f"{path.parent.name}/{path.name}")
def test_every_flag_has_help_and_the_shared_names(path):
    flags = script_flags(path)
    assert flags, f"{path.name} has no command-line flags?"
    assert [flag for flag, documented, _ in flags if not documented] == []
    assert [flag for flag, _, _ in flags if flag in RENAMED] == []


def commands(text: str) -> list[list[str]]:
    """Command lines that run a script of examples/, scripts/ or benchmarks/, continuation lines joined."""
    text = text.replace("\\\n", " ")
    found = []
    for match in re.finditer(r"python3? ((?:examples|scripts|benchmarks)/\w+\.py)([^\n`|;&]*)", text):
        found.append([match.group(1), *shlex.split(match.group(2).split("#")[0])])
    return found


@pytest.mark.parametrize(
    "document", ["README.md", "RESULTS.md", "docs/benchmarks.md", "docs/defaults.md", "Makefile", "benchmarks/gpu.sh"]
)
def test_documented_commands_use_flags_their_script_has(document):
    found = commands((ROOT / document).read_text())
    assert found
    for script, *arguments in found:
        known = accepted(ROOT / script)
        unknown = [a.split("=")[0] for a in arguments if a.startswith("-") and a.split("=")[0] not in known]
        assert not unknown, f"{document}: {script} has no {unknown}"


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda path: f"{path.parent.name}/{path.name}")
def test_help_exits_zero(path):
    result = subprocess.run([sys.executable, str(path), "--help"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "usage:" in result.stdout
