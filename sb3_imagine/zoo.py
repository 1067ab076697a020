"""Train and watch IMAGINE with the RL Baselines3 Zoo, ImagineDDPG's schedule included.

::

    python -m sb3_imagine.zoo train --algo imagine_ddpg --env Playground-v1 --gym-packages playground_env -f runs/zoo
    python -m sb3_imagine.zoo enjoy --algo imagine_ddpg --env Playground-v1 --gym-packages playground_env -f runs/zoo

(``imagine-zoo train ...`` and ``imagine-zoo enjoy ...`` once the package is installed.) The arguments after
``train`` or ``enjoy`` are rl_zoo3's own (``python -m rl_zoo3.train --help``); with ``--algo imagine_ddpg`` and no
``--conf-file``, the hyperparameters are the ones this package ships, ``sb3_imagine/hyperparams/imagine_ddpg.yml``.

Why a launcher rather than ``python -m rl_zoo3.train``: rl_zoo3 (2.9) checks ``--algo`` against its ``ALGOS``
table while it parses the command line, before it imports ``--gym-packages``, so no installed package can add an
algorithm to a plain ``python -m rl_zoo3.train``. The zoo's documentation adds algorithms the same way (its SBX
guide: a ``train_sbx.py`` that fills ``rl_zoo3.ALGOS`` and calls ``rl_zoo3.train.train()``); this module is that
script for ``ImagineDDPG``. ``enjoy`` loads the agent without an env and with ``buffer_size=1`` (the zoo passes
the env only to buffers whose class name contains "HerReplayBuffer"); ``ImagineDDPG`` supports both.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from sb3_imagine.ddpg import ImagineDDPG

ALGO = "imagine_ddpg"
HYPERPARAMS = Path(__file__).resolve().parent / "hyperparams" / f"{ALGO}.yml"
COMMANDS = ("train", "enjoy")
MODULE_COMMAND = "python -m sb3_imagine.zoo"


def usage(program: str) -> str:
    """The usage line, naming the command as it was typed: ``imagine-zoo`` or ``python -m sb3_imagine.zoo``."""
    return (
        f"usage: {program} {{{','.join(COMMANDS)}}} [rl_zoo3 arguments], e.g. "
        f"{program} train --algo {ALGO} --env Playground-v1 --gym-packages playground_env "
        f"(rl_zoo3's arguments: {program} train --help, or enjoy --help)"
    )


def program_name(argv0: str) -> str:
    """How the launcher was started: the installed command's name, or ``python -m sb3_imagine.zoo`` (whose argv[0] is
    this file's path)."""
    name = Path(argv0).name
    return MODULE_COMMAND if not name or name.endswith(".py") or name == "-c" else name


def register() -> None:
    """Add ``ImagineDDPG`` to rl_zoo3's algorithms as ``"imagine_ddpg"`` (idempotent)."""
    try:
        from rl_zoo3 import ALGOS
    except ImportError as error:
        raise SystemExit('the zoo launcher needs rl_zoo3: pip install "sb3-imagine[zoo]"') from error
    # rl_zoo3.train, rl_zoo3.enjoy and rl_zoo3.exp_manager share this one dict.
    ALGOS[ALGO] = ImagineDDPG


def zoo_arguments(command: str, arguments: Sequence[str]) -> list[str]:
    """rl_zoo3's arguments: ``arguments``, plus the shipped hyperparameters when training ``imagine_ddpg`` without
    a ``--conf-file``."""
    arguments = list(arguments)
    algo = next((arguments[i + 1] for i, a in enumerate(arguments[:-1]) if a == "--algo"), None)
    algo = algo or next((a.split("=", 1)[1] for a in arguments if a.startswith("--algo=")), None)
    has_conf = any(a in ("-conf", "--conf-file") or a.startswith("--conf-file=") for a in arguments)
    if command == "train" and algo == ALGO and not has_conf:
        arguments += ["--conf-file", str(HYPERPARAMS)]
    return arguments


def main(argv: Sequence[str] | None = None) -> None:
    """``imagine-zoo {train,enjoy} [rl_zoo3 arguments]`` (or ``python -m sb3_imagine.zoo ...``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] in (["-h"], ["--help"]):
        print(usage(program_name(sys.argv[0])))
        return
    if not argv or argv[0] not in COMMANDS:
        raise SystemExit(usage(program_name(sys.argv[0])))
    command, arguments = argv[0], zoo_arguments(argv[0], argv[1:])
    register()
    sys.argv = [f"rl_zoo3.{command}", *arguments]
    if command == "train":
        from rl_zoo3.train import train

        train()
    else:
        from rl_zoo3.enjoy import enjoy

        enjoy()


if __name__ == "__main__":
    main()
