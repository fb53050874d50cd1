"""The ``grasp-studio`` command: one subcommand per job, each a thin wrapper of the stages.

Only the chosen subcommand's module is imported, and its options are built by tyro from its
signature; the top-level ``--help`` imports none of them (it answers without torch).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from grasp_studio.errors import GraspStudioError


class Command(NamedTuple):
    """Where a subcommand lives, and the one line the top-level ``--help`` shows for it (the
    first line of its docstring; a test keeps the two the same)."""

    module: str
    function: str
    summary: str


COMMANDS: dict[str, Command] = {
    "train": Command(
        "learning",
        "train",
        "Train a network with the recipe of the shipped networks (the paper's RMSprop, plateau "
        "decay and batch 16, plus the additions listed in docs/training.md).",
    ),
    "eval": Command(
        "learning",
        "eval_",
        "Evaluate a checkpoint: IoU of the graspable class per object, category and overall.",
    ),
    "finetune": Command(
        "finetune",
        "finetune",
        "Fine-tune a network on label sets (objects with their .labels.npz), into a new "
        "checkpoint.",
    ),
    "objects": Command(
        "objects",
        "objects",
        "Objects: generate labelled sample objects, export labelled objects, inspect files.",
    ),
    "app": Command(
        "studio",
        "app",
        "Serve the studio in the browser: paint labels, predict, plan and replay grasps.",
    ),
    "trials": Command(
        "simulation",
        "trials",
        "Simulated grasp trials: place, perceive, predict, plan, grasp, lift, shake, judge.",
    ),
    "sweep": Command(
        "sweep",
        "sweep",
        "Robustness sweep (the paper's Fig. 9): success rate vs point density and vs noise.",
    ),
    "clutter": Command(
        "clutter",
        "clutter",
        "Clear cluttered tables: build a pile or packed scene, perceive it, grasp one object "
        "after another until the table is clear, no grasp is found, or 2 grasps in a row failed.",
    ),
    "plan": Command(
        "planning",
        "plan",
        "Plan a grasp for a mesh or point-cloud file: print the grasp and the time of each stage.",
    ),
    "bench": Command(
        "planning",
        "bench",
        "Time the chain (cleaning, voxelize, predict, plan, total) per network; medians after "
        "a warm-up.",
    ),
    "grasps": Command(
        "grasps",
        "grasps",
        "Grasp outcomes from the simulator (collect) and the success model (train).",
    ),
    "data": Command(
        "data",
        "data",
        "The paper's dataset: download it (checked by its SHA-256), or say where it is read from.",
    ),
}


def command_function(name: str) -> Callable[..., Any]:
    """The function behind subcommand ``name`` (its module imported now)."""
    command = COMMANDS[name]
    module = importlib.import_module(f"grasp_studio.commands.{command.module}")
    function: Callable[..., Any] = getattr(module, command.function)
    return function


def _usage() -> str:
    return f"usage: grasp-studio [-h] {{{','.join(COMMANDS)}}} ..."


def _print_help() -> None:
    import textwrap

    width = max(len(name) for name in COMMANDS)
    print(_usage())
    print("\nThe studio, training, planning and simulated trials of grasp_studio.")
    print("Run `grasp-studio COMMAND --help` for a command's options.\n\ncommands:")
    for name, command in COMMANDS.items():
        lines = textwrap.wrap(command.summary, width=96 - width - 4)
        print(f"  {name:<{width}}  {lines[0]}")
        for line in lines[1:]:
            print(f"  {'':<{width}}  {line}")


def main(argv: Sequence[str] | None = None) -> None:
    """Entry point. Bare ``grasp-studio`` starts the browser studio."""
    args = list(sys.argv[1:] if argv is None else argv)
    # Bare `grasp-studio` (or `grasp-studio --port 0`) starts the studio.
    if not args or (args[0].startswith("-") and args[0] not in ("-h", "--help")):
        args = ["app", *args]
    if args[0] in ("-h", "--help"):
        _print_help()
        return
    if args[0] not in COMMANDS:
        print(_usage(), file=sys.stderr)
        print(
            f"error: unknown command {args[0]!r}; choose one of {', '.join(COMMANDS)}",
            file=sys.stderr,
        )
        raise SystemExit(2)
    try:
        import tyro

        from grasp_studio.option_checks import checked

        # The shared bounds (seeds, threads, points, ports, devices, hosts) before any work.
        function = checked(command_function(args[0]))

        tyro.cli(
            function,
            prog=f"grasp-studio {args[0]}",
            args=args[1:],
            config=(tyro.conf.FlagCreatePairsOff,),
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
