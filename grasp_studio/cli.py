"""The ``grasp-studio`` command: one subcommand per job, each a thin wrapper of the stages."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

from grasp_studio.errors import GraspStudioError


def _commands() -> dict[str, Callable[..., Any]]:
    from grasp_studio.commands import (
        clutter,
        finetune,
        learning,
        objects,
        planning,
        simulation,
        studio,
        sweep,
    )

    return {
        "train": learning.train,
        "eval": learning.eval_,
        "finetune": finetune.finetune,
        "objects": objects.objects,
        "app": studio.app,
        "trials": simulation.trials,
        "sweep": sweep.sweep,
        "clutter": clutter.clutter,
        "plan": planning.plan,
        "bench": planning.bench,
    }


def main(argv: Sequence[str] | None = None) -> None:
    """Entry point. Bare ``grasp-studio`` starts the browser studio."""
    import tyro

    args = list(sys.argv[1:] if argv is None else argv)
    commands = _commands()
    # Bare `grasp-studio` (or `grasp-studio --port 0`) starts the studio.
    if "app" in commands and (
        not args or (args[0].startswith("-") and args[0] not in ("-h", "--help"))
    ):
        args = ["app", *args]
    try:
        tyro.extras.subcommand_cli_from_dict(
            commands, prog="grasp-studio", args=args, config=(tyro.conf.FlagCreatePairsOff,)
        )
    except GraspStudioError as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        # Ctrl-C where a command has no clean stop of its own: a line, not a traceback.
        print("\ninterrupted", file=sys.stderr)
        raise SystemExit(130) from None
    except OSError as error:
        # A path argument the system refuses (missing, a folder, no permission, disk full).
        where = f"{error.filename}: " if error.filename else ""
        print(f"error: {where}{error.strerror or error}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
